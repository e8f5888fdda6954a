"""The console's web server (aiohttp, on the station's own event loop).

Routes, each behind the token (`gcs.console.access`):

- `GET /`: the page (HTML with its CSS and JavaScript inline, under a Content-Security-Policy
  that allows exactly those by hash and requests to this server);
- live (`swarm-gcs serve` / `sim --console`): `GET /api/state`, the station's latest published
  snapshot (`gcs.station.operator.snapshot`, the same object the terminal live view reads;
  503 before the first), `GET /api/stream`, a WebSocket on which the server sends each new
  snapshot as a text message as it is published (what the page reads: a request per snapshot
  cost the browser four times as much), `GET /api/trail`, the flown path so far,
  `POST /api/command` with
  `{"command": "hold" | "land" | "resume", "vehicles": "all" | [i, ...]}` and
  `POST /api/goal` with `{"drone": i, "goal": [x, y, z]}` (fleet frame [m]); commands answer
  one outcome per vehicle, 403 for a read-only token, 400 for a malformed body, 409 when the
  station cannot take them now;
- replay (`swarm-gcs view`): `GET /api/replay`, the run (`gcs.console.replay`).

A request costs the station nothing but the answer: the snapshot's JSON is encoded once per
snapshot and shared by every request and stream, and no handler touches the setpoint streams.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hashlib
import json
import logging
import math
import re
from importlib.resources import files
from typing import TYPE_CHECKING, Any

from aiohttp import WSCloseCode, web

from gcs.console.access import Access
from gcs.console.settings import ConsoleSettings
from gcs.exceptions import GcsError, OperatorCommandError

if TYPE_CHECKING:
    from gcs.console.replay import Replay
    from gcs.station.ground_station import GroundStation

logger = logging.getLogger(__name__)

MAX_BODY = 64 * 1024
"""[bytes] Largest request body (a command is tens of bytes)."""
CLOSE_TIMEOUT = 2.0
"""[s] For a page's stream to close when the console stops."""

ACCESS = web.AppKey("access", Access)
SCRIPTS = ("views.js", "console.js")
"""The page's scripts, inlined in this order: the views, then the console that uses them."""


def _hash(text: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


class Page:
    """The page, its script and style inlined, and the CSP header that allows just those."""

    def __init__(self, mode: str, read_only: bool) -> None:
        static = files("gcs.console") / "static"
        html = (static / "console.html").read_text(encoding="utf-8")
        style = (static / "console.css").read_text(encoding="utf-8")
        script = "\n".join(
            (static / name).read_text(encoding="utf-8") for name in SCRIPTS
        )
        html = html.replace("{{MODE}}", mode).replace("{{READ_ONLY}}", str(read_only).lower())
        html = html.replace("/*{{STYLE}}*/", style).replace("/*{{SCRIPT}}*/", script)
        self.body = html.encode()
        inline_style = re.search(r"<style>(.*?)</style>", html, re.S)
        inline_script = re.search(r"<script>(.*?)</script>", html, re.S)
        assert inline_style is not None and inline_script is not None
        self.policy = (
            "default-src 'none'; "
            f"script-src {_hash(inline_script.group(1))}; "
            f"style-src {_hash(inline_style.group(1))}; "
            "connect-src 'self'; img-src 'self' data:; "
            "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
        )


def _json(payload: Any, status: int = 200) -> web.Response:
    return web.json_response(payload, status=status, dumps=lambda o: json.dumps(o, allow_nan=False))


@web.middleware
async def _require_token(request: web.Request, handler: Any) -> web.StreamResponse:
    access = request.app[ACCESS]
    if not access.allows(request.query, request.headers):
        return web.json_response(
            {"error": "this console needs its token: open the URL printed at start "
                      "(?token=...) or send Authorization: Bearer <token>"},
            status=401,
            headers={"WWW-Authenticate": 'Bearer realm="swarm-gcs console"'},
        )  # fmt: skip
    response = await handler(request)
    response.headers["Cache-Control"] = "no-store"
    response.headers["X-Content-Type-Options"] = "nosniff"
    response.headers["Referrer-Policy"] = "no-referrer"
    return response


class ConsoleServer:
    """The console on `settings`' address: live for `station`, or replaying `replay`.

    `start()` binds and returns the URL with the token (`url`); `stop()` closes it.
    """

    def __init__(
        self,
        settings: ConsoleSettings,
        *,
        station: GroundStation | None = None,
        replay: Replay | None = None,
        access: Access | None = None,
    ) -> None:
        if (station is None) == (replay is None):
            raise ValueError("a console shows either a station (live) or a replay")
        self.settings = settings
        self.station = station
        self.replay = replay
        self.access = access or Access(read_only=settings.read_only or replay is not None)
        self.page = Page("live" if station is not None else "replay", not self.access.can_command)
        self._runner: web.AppRunner | None = None
        self._streams: set[web.WebSocketResponse] = set()
        self.port: int | None = None

    def app(self) -> web.Application:
        app = web.Application(middlewares=[_require_token], client_max_size=MAX_BODY)
        app[ACCESS] = self.access
        app.router.add_get("/", self._page)
        if self.station is not None:
            app.router.add_get("/api/state", self._state)
            app.router.add_get("/api/stream", self._stream)
            app.router.add_get("/api/trail", self._trail)
            app.router.add_post("/api/command", self._command)
            app.router.add_post("/api/goal", self._goal)
        else:
            app.router.add_get("/api/replay", self._replay)
        return app

    async def start(self) -> str:
        if self.station is not None:
            self.station.snapshots.watch()
        self._runner = web.AppRunner(self.app(), access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.settings.host, self.settings.port)
        try:
            await site.start()
        except OSError as e:
            await self._runner.cleanup()
            self._runner = None
            if self.station is not None:
                self.station.snapshots.unwatch()
            raise GcsError(
                f"console: cannot listen on {self.settings.host}:{self.settings.port} ({e}); "
                "give another HOST:PORT to --console (port 0: a free one)"
            ) from e
        self.port = int(self._runner.addresses[0][1])  # the bound one (0 asks the kernel)
        logger.info("console on %s:%d", self.settings.host, self.port)
        return self.url

    @property
    def url(self) -> str:
        host = self.settings.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}/?token={self.access.token}"

    async def stop(self) -> None:
        runner, self._runner = self._runner, None
        if runner is not None:
            if self._streams:  # else the server waits for them to end
                closing = [s.close(code=WSCloseCode.GOING_AWAY) for s in self._streams]
                with contextlib.suppress(asyncio.TimeoutError, ConnectionError):
                    await asyncio.wait_for(asyncio.gather(*closing), CLOSE_TIMEOUT)
            await runner.cleanup()
            if self.station is not None:
                self.station.snapshots.unwatch()

    # --- handlers ----------------------------------------------------------------------------

    async def _page(self, request: web.Request) -> web.Response:
        return web.Response(
            body=self.page.body,
            content_type="text/html",
            charset="utf-8",
            headers={"Content-Security-Policy": self.page.policy},
        )

    async def _state(self, request: web.Request) -> web.Response:
        assert self.station is not None
        snapshot = self.station.snapshots.latest
        if snapshot is None:
            return _json({"error": "the station has published no snapshot yet"}, 503)
        return web.Response(body=snapshot.json, content_type="application/json")

    async def _stream(self, request: web.Request) -> web.WebSocketResponse:
        assert self.station is not None
        snapshots = self.station.snapshots
        stream = web.WebSocketResponse(max_msg_size=MAX_BODY)
        await stream.prepare(request)

        async def send() -> None:
            seq = -1
            with contextlib.suppress(ConnectionError):  # the page went
                while not stream.closed:
                    snapshot = await snapshots.newer(seq)
                    seq = snapshot.seq
                    await stream.send_str(snapshot.text)

        sender = asyncio.create_task(send())
        self._streams.add(stream)
        try:
            async for _ in stream:  # the page sends nothing; this ends when it closes
                pass
        finally:
            self._streams.discard(stream)
            sender.cancel()
        return stream

    async def _trail(self, request: web.Request) -> web.Response:
        assert self.station is not None
        return _json(self.station.snapshots.trail())

    async def _replay(self, request: web.Request) -> web.Response:
        assert self.replay is not None
        return web.Response(body=self.replay.json, content_type="application/json")

    async def _body(self, request: web.Request) -> dict[str, Any] | web.Response:
        """A command's JSON object, or the answer that refuses it (403, 400)."""
        if not self.access.can_command:
            return _json({"error": "this console's token is read-only: no commands"}, 403)
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError) as e:
            return _json({"error": f"expected a JSON object: {e}"}, 400)
        if not isinstance(body, dict):
            return _json({"error": "expected a JSON object"}, 400)
        return body

    async def _command(self, request: web.Request) -> web.Response:
        assert self.station is not None
        body = await self._body(request)
        if isinstance(body, web.Response):
            return body
        commands = self.station.commands
        try:
            vehicles = commands.vehicles(body.get("vehicles", "all"))
            # shielded: a page that goes away mid-command must not leave it half done
            outcomes = await asyncio.shield(commands.run(str(body.get("command")), vehicles))
        except ValueError as e:
            return _json({"error": str(e)}, 400)
        except OperatorCommandError as e:
            return _json({"error": str(e)}, 409)
        return _json({"t": _time(self.station), "outcomes": [o.as_dict() for o in outcomes]})

    async def _goal(self, request: web.Request) -> web.Response:
        assert self.station is not None
        body = await self._body(request)
        if isinstance(body, web.Response):
            return body
        try:
            outcome = self.station.commands.set_goal(body.get("drone"), body.get("goal"))
        except ValueError as e:
            return _json({"error": str(e)}, 400)
        except OperatorCommandError as e:
            return _json({"error": str(e)}, 409)
        return _json({"t": _time(self.station), "outcomes": [outcome.as_dict()]})


def announce(url: str) -> None:
    """Print the console's URL (with its token) on stdout, as Jupyter does."""
    print(f"console: {url}", flush=True)


def _time(station: GroundStation) -> float | None:
    t = station.time()
    return round(t, 3) if math.isfinite(t) else None
