"""The operator console: one web page, served from the station's own process, that shows the
fleet (top and side views, plans, goals, separation rings, the closest pair, trails), a vehicle
table, the fleet's figures and an event log, and sends hold / land / resume / goal commands;
or replays a finished run (`swarm-gcs view`).

- `settings`: `--console HOST:PORT` and `--console-read-only`;
- `access`: the token every route asks for (query `token` or `Authorization: Bearer`);
- `server`: the aiohttp application, live (a `GroundStation`'s published snapshots, sent to
  the page on a WebSocket as they come, and its operator commands) or replaying (`replay`: a
  run directory's files);
- `static/`: the page (plain HTML, CSS and JavaScript with SVG and canvas, no build step,
  nothing vendored): `views.js` draws the top and side views, `console.js` the tables, the log
  and the commands.

In the layer of `gcs.results`: may import `gcs.station` and below, `planner` and `flightmath`;
`gcs.simflight` and `gcs.cli` use it.
"""
