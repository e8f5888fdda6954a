"""The console's server over real HTTP on loopback, in front of a station flying fake vehicles
in real time: every route asks for the token (401 without), /api/state is the station's
published snapshot and /api/stream sends each new one, a read-only token cannot command (403),
commands and goals answer one outcome per vehicle, malformed ones are refused with the reason
(400, 409)."""

from __future__ import annotations

import asyncio
import base64
import hashlib
import json
import re
import time
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from station_fakes import ScriptedPlanner, fake_station, line_scenario

from gcs.cli.main import build_parser
from gcs.console.access import Access
from gcs.console.server import ConsoleServer
from gcs.console.settings import ConsoleSettings, console_settings, parse_address
from gcs.station.operator.goals import parse_goal

ROUTES = [("GET", "/"), ("GET", "/api/state"), ("GET", "/api/stream"), ("GET", "/api/trail"),
          ("POST", "/api/command"), ("POST", "/api/goal")]  # fmt: skip


def base(server: ConsoleServer) -> str:
    return f"http://127.0.0.1:{server.port}"


async def call(
    http: aiohttp.ClientSession, method: str, url: str, token: str | None = None,
    payload: Any = None, bearer: bool = True, raw: bytes | None = None,
) -> tuple[int, Any]:
    headers, params = {}, {}
    if token is not None and bearer:
        headers["Authorization"] = f"Bearer {token}"
    elif token is not None:
        params["token"] = token
    data = raw if raw is not None else (None if payload is None else json.dumps(payload))
    if data is not None:
        headers["Content-Type"] = "application/json"
    async with http.request(method, url, headers=headers, params=params, data=data) as r:
        text = await r.text()
        try:
            return r.status, json.loads(text)
        except ValueError:
            return r.status, text


def test_the_token_read_only_consoles_and_commands_over_http() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main() -> None:
        gcs, fakes = fake_station(scenario, time.monotonic, planner)  # type: ignore[arg-type]
        operator = ConsoleServer(ConsoleSettings("127.0.0.1", 0), station=gcs)
        viewer = ConsoleServer(ConsoleSettings("127.0.0.1", 0, read_only=True), station=gcs)
        async with gcs, aiohttp.ClientSession() as http:
            await operator.start()
            await viewer.start()
            assert operator.url == f"http://127.0.0.1:{operator.port}/?token={operator.access.token}"
            token = operator.access.token
            # before the station publishes: 503; a command before the flight: 409
            status, body = await call(http, "GET", base(operator) + "/api/state", token)
            assert status == 503 and "no snapshot yet" in body["error"]
            status, body = await call(http, "POST", base(operator) + "/api/command", token,
                                      {"command": "hold", "vehicles": "all"})  # fmt: skip
            assert status == 409 and "the station is idle, not flying" in body["error"]
            await gcs.start()
            await asyncio.sleep(0.5)

            # every route asks for the token: none, a wrong one, the other console's
            for method, route in ROUTES:
                for wrong in (None, "x" * len(token), viewer.access.token):
                    for bearer in (True, False):
                        status, body = await call(http, method, base(operator) + route, wrong,
                                                  {"command": "hold"}, bearer)  # fmt: skip
                        assert status == 401, (method, route, wrong, bearer, status)
            assert [f.mode for f in fakes] == ["OFFBOARD"] * 3  # nothing got through

            # with it (query or Bearer): the page, under its policy, and the snapshot
            async with http.get(base(operator) + "/", params={"token": token}) as r:
                page = await r.text()
                policy = r.headers["Content-Security-Policy"]
                assert r.status == 200 and r.headers["Cache-Control"] == "no-store"
            script = re.search(r"<script>(.*?)</script>", page, re.S)
            assert script is not None and 'data-read-only="false"' in page
            digest = base64.b64encode(hashlib.sha256(script.group(1).encode()).digest())
            assert f"script-src 'sha256-{digest.decode()}'" in policy
            status, state = await call(http, "GET", base(operator) + "/api/state", token,
                                       bearer=False)  # fmt: skip
            latest = gcs.snapshots.latest
            assert status == 200 and latest is not None
            assert state["seq"] <= latest.seq and len(state["vehicles"]) == 3
            if state["seq"] == latest.seq:
                assert state == json.loads(json.dumps(latest.as_dict()))

            # the stream (read-only tokens too): each new snapshot, as published
            url = base(viewer) + "/api/stream"
            async with http.ws_connect(url, params={"token": viewer.access.token}) as stream:
                first = json.loads(await stream.receive_str(timeout=2))
                second = json.loads(await stream.receive_str(timeout=2))
                assert first["seq"] >= state["seq"] and second["seq"] > first["seq"]
                latest = gcs.snapshots.latest
                assert latest is not None and second["seq"] <= latest.seq

            # the read-only token looks but cannot command
            status, state = await call(http, "GET", base(viewer) + "/api/state",
                                       viewer.access.token)  # fmt: skip
            assert status == 200 and state["state"] == "flying"
            for route, payload in (("/api/command", {"command": "hold", "vehicles": "all"}),
                                   ("/api/goal", {"drone": 0, "goal": [3.0, 0.0, 1.0]})):
                status, body = await call(http, "POST", base(viewer) + route,
                                          viewer.access.token, payload)  # fmt: skip
                assert status == 403 and "read-only" in body["error"]
            await asyncio.sleep(0.2)
            assert [f.mode for f in fakes] == ["OFFBOARD"] * 3
            assert gcs.mission.goal(0).tolist() == [1.0, 0.0, 1.0]

            # malformed commands and goals: 400 with the reason (a goal's, as over zenoh)
            for payload, reason in (
                ({"command": "hold", "vehicles": [7]}, "drone 7 is not in this fleet of 3"),
                ({"command": "hold", "vehicles": "some"}, 'expected "all" or a list'),
            ):
                status, body = await call(http, "POST", base(operator) + "/api/command",
                                          token, payload)  # fmt: skip
                assert status == 400 and reason in body["error"], body
            status, body = await call(http, "POST", base(operator) + "/api/command", token,
                                      raw=b"{not json")  # fmt: skip
            assert status == 400 and body["error"].startswith("expected a JSON object")
            status, body = await call(http, "POST", base(operator) + "/api/command", token,
                                      {"command": "explode", "vehicles": "all"})  # fmt: skip
            assert status == 409 and "unknown" in body["error"]
            status, body = await call(http, "POST", base(operator) + "/api/goal", token,
                                      {"drone": 1, "goal": [1, "two", 3]})  # fmt: skip
            with pytest.raises(ValueError) as zenoh:
                parse_goal("swarm-gcs/sim/goal/1", b'[1, "two", 3]', 3)
            assert status == 400 and str(zenoh.value).endswith(body["error"])

            # the operator's token commands: a goal, then hold all (one outcome per vehicle)
            status, body = await call(http, "POST", base(operator) + "/api/goal", token,
                                      {"drone": 0, "goal": [3.0, 0.0, 1.0]})  # fmt: skip
            assert status == 200 and body["outcomes"][0]["ok"]
            assert gcs.mission.goal(0).tolist() == [3.0, 0.0, 1.0]
            status, body = await call(http, "POST", base(operator) + "/api/command", token,
                                      {"command": "hold", "vehicles": "all"})  # fmt: skip
            assert status == 200 and [o["ok"] for o in body["outcomes"]] == [True] * 3
            assert [f.mode for f in fakes] == ["HOLD"] * 3
            await gcs.finish()
            await operator.stop()
            await viewer.stop()

    asyncio.run(main())


def test_console_flags_and_addresses() -> None:
    args = build_parser("sim").parse_args(
        ["sim", "x.toml", "--console", "0.0.0.0:8765", "--console-read-only"]
    )
    assert console_settings(args) == ConsoleSettings("0.0.0.0", 8765, read_only=True)
    args = build_parser("serve").parse_args(["serve", "fleet.toml", "--console", "8000"])
    assert console_settings(args) == ConsoleSettings("127.0.0.1", 8000, read_only=False)
    assert console_settings(build_parser("sim").parse_args(["sim", "x.toml"])) is None
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("host:", "127.0.0.1:70000", "abc"):
        with pytest.raises(Exception, match="expected HOST:PORT with a port in 0..65535"):
            parse_address(bad)


def test_tokens_are_random_and_taken_from_query_or_bearer_only() -> None:
    a, b = Access(), Access()
    assert a.token != b.token and len(a.token) >= 43
    assert a.allows({"token": a.token}, {})
    assert a.allows({}, {"Authorization": f"Bearer {a.token}"})
    assert a.allows({}, {"Authorization": f"bearer  {a.token}"})
    assert not a.allows({}, {"Authorization": f"Basic {a.token}"})
    assert not a.allows({"token": a.token[:-1]}, {})
    assert not a.allows({"token": ""}, {"Authorization": f"Bearer {a.token}"})  # query first
    assert not Access(read_only=True).can_command and a.can_command


def test_a_console_on_a_port_in_use_is_a_clear_error() -> None:
    from gcs.console.replay import Replay
    from gcs.exceptions import GcsError

    async def main() -> None:
        replay = Replay(Path("run"), {"t": []})
        first = ConsoleServer(ConsoleSettings("127.0.0.1", 0), replay=replay)
        await first.start()
        try:
            second = ConsoleServer(ConsoleSettings("127.0.0.1", first.port or 0), replay=replay)
            with pytest.raises(GcsError, match=f"console: cannot listen on 127.0.0.1:{first.port}"):
                await second.start()
        finally:
            await first.stop()

    asyncio.run(main())
