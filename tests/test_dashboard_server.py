"""The dashboard's web server (deploy/dashboard/server.py) on a loopback socket: routes, read-only, the stream.

No Zenoh: the live stream is served from a :class:`LiveFeed` fed by the test.
"""

from __future__ import annotations

import asyncio
import json
import socket
from pathlib import Path
from typing import Any

import pytest
from aiohttp.test_utils import TestClient, TestServer

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import VisitReport
from trustpatrol.deploy.dashboard import server
from trustpatrol.deploy.dashboard.feed import LiveFeed
from trustpatrol.deploy.dashboard.scene import build_scene
from trustpatrol.deploy.dashboard.server import ReplaySource, make_app
from trustpatrol.deploy.inprocess import InProcessRun

RUN = "run-srv"


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    scenario = override(load_scenario(default_scenario_path()), {"duration_s": 300.0})
    folder = tmp_path_factory.mktemp("server-run")
    InProcessRun(scenario).run().write(folder)
    return folder


class FakeLive:
    """A live source without Zenoh: the test feeds its feed."""

    mode = "live"

    def __init__(self) -> None:
        scenario = load_scenario(default_scenario_path())
        self.feed = LiveFeed(build_scene(scenario, build_world(scenario)), RUN)
        self.generation = 1
        self.wall = 0.0

    def snapshot(self) -> dict[str, Any]:
        return self.feed.snapshot(self.wall)

    def cursor(self) -> dict[str, int]:
        return self.feed.cursor()

    def delta(self, cursor: dict[str, int]) -> tuple[dict[str, Any] | None, dict[str, int]]:
        return self.feed.delta(cursor, self.wall)


async def client_for(source: Any) -> TestClient:
    client = TestClient(TestServer(make_app(source), host="127.0.0.1"))
    await client.start_server()
    return client


async def test_replay_routes_serve_the_page_its_files_and_the_run(run_folder: Path) -> None:
    client = await client_for(ReplaySource(run_folder))
    try:
        page = await client.get("/")
        assert page.status == 200 and "app.js" in await page.text()
        assert "default-src 'self'" in page.headers["Content-Security-Policy"]
        for name in ("app.js", "store.js", "mapview.js", "charts.js", "panels.js", "util.js", "style.css"):
            assert (await client.get(f"/static/{name}")).status == 200, name
        assert await (await client.get("/api/info")).json() == {"mode": "replay"}
        run = await client.get("/api/run", headers={"Accept-Encoding": "gzip"})
        assert run.status == 200 and run.headers.get("Content-Encoding") == "gzip"
        doc = await run.json()
        assert doc["mode"] == "replay" and doc["scene"]["robots"][0] == "r1"
        assert (await client.get("/api/live")).status == 404
    finally:
        await client.close()


async def test_it_is_read_only_and_answers_loopback_names_only(run_folder: Path) -> None:
    client = await client_for(ReplaySource(run_folder))
    try:
        for method in ("POST", "PUT", "DELETE"):
            assert (await client.request(method, "/api/run")).status == 405, method
        assert (await client.get("/static/../replay.py")).status in (403, 404)
        assert (await client.get("/", headers={"Host": "attacker.example:8765"})).status == 421
        assert (await client.get("/", headers={"Host": "localhost:8765"})).status == 200
    finally:
        await client.close()


async def next_event(stream: Any) -> tuple[str, dict[str, Any]]:
    name, data = "", ""
    while True:
        line = (await asyncio.wait_for(stream.readline(), 5.0)).decode().rstrip("\n")
        if line.startswith("event: "):
            name = line[7:]
        elif line.startswith("data: "):
            data = line[6:]
        elif line == "" and name:
            return name, json.loads(data)


async def test_the_live_stream_sends_a_snapshot_then_batched_deltas_at_a_bounded_rate(monkeypatch) -> None:
    monkeypatch.setattr(server, "RATE_HZ", 40.0)
    source = FakeLive()
    client = await client_for(source)
    try:
        response = await client.get("/api/live")
        assert response.headers["Content-Type"] == "text/event-stream"
        name, doc = await next_event(response.content)
        assert name == "snapshot" and doc["mode"] == "live" and doc["run"]["id"] == RUN
        for seq in range(1, 301):  # a burst of 300 visits between two deltas
            source.feed.on_message(keys.visit(RUN, "r1"), VisitReport(sender="r1", seq=seq, t=seq * 0.1, node=1), 0.0)
        loop = asyncio.get_running_loop()
        started, seen, deltas = loop.time(), 0, 0
        while seen < 300:
            name, delta = await next_event(response.content)
            assert name == "delta"
            deltas += 1
            seen += len(delta["series"].get("visits", [[]])[0])
        assert seen == 300 and deltas <= 2  # batched: one delta carries the burst
        for _ in range(8):
            await next_event(response.content)
        assert loop.time() - started >= 8 / 40.0  # never faster than the rate bound
        source.generation += 1  # a new run: the page gets a new snapshot
        names = [(await next_event(response.content))[0] for _ in range(2)]
        assert "snapshot" in names
    finally:
        await client.close()


def test_the_command_line_refuses_what_it_cannot_serve(run_folder: Path, tmp_path: Path, capsys) -> None:
    from trustpatrol.deploy.dashboard.command import main

    assert main([str(tmp_path)]) == 2
    assert "no summary.json" in capsys.readouterr().err
    assert main([]) == 2
    assert "--router" in capsys.readouterr().err
    assert main([str(run_folder), "--run-id", "run-x"]) == 2
    assert main([str(run_folder), "--reference", "-3"]) == 2
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        assert main([str(run_folder), "--port", str(taken.getsockname()[1])]) == 2
    assert "cannot listen on 127.0.0.1" in capsys.readouterr().err
