"""The dashboard's web server (aiohttp): the page, its static files and the run's data; read-only.

Routes, all GET:

* ``/``: the page; ``/static/*``: its scripts and styles (package data, nothing from outside);
* ``/api/info``: ``{"mode": "replay" | "live"}``;
* ``/api/run`` (replay): the whole run document, once (gzip when the browser takes it);
* ``/api/live`` (live): server-sent events, ``snapshot`` (the document so far) and then ``delta``
  (what is new) at most :data:`RATE_HZ` times a second, whatever the run's message rate: every delta
  batches what came since the last one, and a page that falls behind gets bigger batches, never a queue.

There are no control endpoints: nothing the page sends can reach the run. The content security policy
allows only this origin, and a server bound to a loopback address answers only requests addressed to a
loopback name (a web page elsewhere cannot read it through DNS rebinding).
"""

from __future__ import annotations

import asyncio
import importlib.resources
import ipaddress
import logging
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import msgspec
from aiohttp import web

from trustpatrol.deploy.dashboard.replay import load_replay

log = logging.getLogger(__name__)

#: Deltas per second sent to each page in live mode.
RATE_HZ = 10.0
STATIC = Path(str(importlib.resources.files("trustpatrol.deploy.dashboard").joinpath("static")))
HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; object-src 'none'; base-uri 'none'; "
                               "frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})


class ReplaySource:
    """A finished run folder, read once at start (a bad folder fails before the server listens)."""

    mode = "replay"

    def __init__(self, folder: Path, *, reference: dict[str, Any] | None = None) -> None:
        self.folder = folder
        self.document = msgspec.json.encode(load_replay(folder, reference=reference))

    async def run(self) -> None:
        """Nothing to follow: a replay is static."""
        await asyncio.Event().wait()


SOURCE = web.AppKey("source", object)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def make_app(source: Any, *, bound_host: str = "127.0.0.1") -> web.Application:
    """The aiohttp application serving ``source`` (a :class:`ReplaySource` or a live source)."""
    guard_host = _is_loopback(bound_host)

    @web.middleware
    async def headers(request: web.Request, handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
                      ) -> web.StreamResponse:
        if guard_host and (request.url.host or "").strip("[]") not in LOOPBACK_NAMES:
            raise web.HTTPMisdirectedRequest(text="this dashboard answers loopback names only\n")
        response = await handler(request)
        response.headers.update(HEADERS)
        return response

    app = web.Application(middlewares=[headers])
    app[SOURCE] = source
    app.router.add_get("/", _index)
    app.router.add_get("/api/info", _info)
    if source.mode == "replay":
        app.router.add_get("/api/run", _run_document)
    else:
        app.router.add_get("/api/live", _live_stream)
    app.router.add_static("/static/", STATIC, show_index=False)
    return app


async def _index(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})


async def _info(request: web.Request) -> web.Response:
    return web.json_response({"mode": request.app[SOURCE].mode}, headers={"Cache-Control": "no-store"})


async def _run_document(request: web.Request) -> web.Response:
    response = web.Response(body=request.app[SOURCE].document, content_type="application/json",
                            headers={"Cache-Control": "no-store"})
    response.enable_compression()
    return response


def _event(name: str, data: dict[str, Any]) -> bytes:
    return b"event: " + name.encode() + b"\ndata: " + msgspec.json.encode(data) + b"\n\n"


async def _live_stream(request: web.Request) -> web.StreamResponse:
    source = request.app[SOURCE]
    response = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store"})
    await response.prepare(request)
    loop = asyncio.get_running_loop()
    generation, cursor = -1, {}
    try:
        while True:
            started = loop.time()
            if source.generation != generation:
                generation = source.generation
                document, cursor = source.snapshot(), source.cursor()  # no await between: consistent
                await response.write(_event("snapshot", document))
            else:
                delta, cursor = source.delta(cursor)
                if delta is None:  # the page's cursor fell off a bounded history: start it again
                    generation = -1
                    continue
                await response.write(_event("delta", delta))
            await asyncio.sleep(max(0.0, started + 1.0 / RATE_HZ - loop.time()))  # the rate bound
    except (ConnectionResetError, ConnectionError):
        log.debug("dashboard: a page went away")
    return response


def url_of(host: str, port: int) -> str:
    """``http://host:port/`` (an IPv6 address in brackets)."""
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


async def serve(source: Any, host: str = "127.0.0.1", port: int = 8765,
                ready: Callable[[str], None] | None = None) -> None:
    """Serve ``source`` on ``host:port`` (0: any free port) until cancelled; ``ready(url)`` once listening.

    Raises:
        OSError: the address cannot be bound (the port is taken, say).
    """
    runner = web.AppRunner(make_app(source, bound_host=host), access_log=None, handle_signals=False)
    await runner.setup()
    try:
        site = web.TCPSite(runner, host, port)
        await site.start()
        bound = runner.addresses[0][1] if runner.addresses else port
        if ready is not None:
            ready(url_of(host, bound))
        await source.run()
    finally:
        await runner.cleanup()
