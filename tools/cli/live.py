"""`polypod live`: a read-only web page for a running `polypod run`.

The run publishes JSON datagrams to a UDP port on 127.0.0.1 (firmware/publish.py);
this command listens there, keeps the last cycles and snapshots, and pushes every
datagram to the open pages by server-sent events. The server has GET routes only and
sends nothing to the run: nothing on the page can move the robot.

Binds 127.0.0.1 by default (and then answers only requests naming a local host, so
another site cannot reach it through DNS rebinding). Another address only with
--bind, and then every request needs the token the command prints. Server: aiohttp;
plots: plotly.js from the plotly package, served from here (no CDN, no build step):
`pip install 'polypod[live]'`.
"""
from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import secrets
import signal
from collections import deque
from importlib import resources

from polypod.firmware.publish import DEFAULT_PORT


def _install_hint() -> str:
    from polypod import install_hint
    return f"the live page needs aiohttp and plotly: {install_hint('live')}"


KEEP_CYCLES, KEEP_STATES, KEEP_FAULTS = 100, 300, 50


def register(sub) -> None:
    p = sub.add_parser("live", help="serve a read-only live page of a running polypod run",
                       description="Serve a read-only web page of a running `polypod run` (robot, simulator or "
                                   "service): contact map, gamma and A_v, joints, servo health, loop timing, faults.")
    p.add_argument("--port", type=int, default=8080, help="HTTP port of the page (default 8080)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1); any other address requires the printed token")
    p.add_argument("--from-port", type=int, default=DEFAULT_PORT,
                   help=f"UDP port the run publishes to (polypod run --live-port; default {DEFAULT_PORT})")
    p.set_defaults(func=live)


class Hub:
    """The last cycles and snapshots of the run, and the open pages' queues."""

    def __init__(self):
        self.clients: set[asyncio.Queue] = set()
        self.reset(None)

    def reset(self, header: dict | None) -> None:
        self.header = header
        self.cycles: deque = deque(maxlen=KEEP_CYCLES)
        self.states: deque = deque(maxlen=KEEP_STATES)
        self.faults: deque = deque(maxlen=KEEP_FAULTS)
        self.summary = None

    def backlog(self) -> str:
        return json.dumps({"type": "hello", "header": self.header, "cycles": list(self.cycles),
                           "states": list(self.states), "faults": list(self.faults), "summary": self.summary})

    def datagram(self, data: bytes) -> None:
        try:
            rec = json.loads(data)
            kind = rec["type"]
        except (ValueError, KeyError, TypeError):
            return
        if kind == "header":
            self.reset(rec)
        elif kind == "cycle":
            self.cycles.append(rec)
        elif kind == "state":
            self.states.append(rec)
            self.faults.extend(rec.get("events", ()))
        elif kind == "event":
            self.faults.append(rec)
        elif kind == "summary":
            self.summary = rec
        text = data.decode("utf-8", "replace")
        for q in self.clients:
            if q.full():          # a page that does not keep up misses messages, never the run
                continue
            q.put_nowait(text)


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, hub: Hub):
        self.hub = hub

    def datagram_received(self, data, addr):
        self.hub.datagram(data)


def make_app(hub: Hub, token: str | None, port: int):
    from aiohttp import web
    local_hosts = {f"{h}:{port}" for h in ("127.0.0.1", "localhost", "[::1]")}
    if port == 80:                         # a browser leaves the default port out of Host
        local_hosts |= {"127.0.0.1", "localhost", "[::1]"}
    page = resources.files("polypod.cli").joinpath("live_page.html").read_text(encoding="utf-8")
    plotly_js = _plotly_js()

    @web.middleware
    async def guard(request, handler):
        if token is None:
            if request.host not in local_hosts:
                raise web.HTTPForbidden(text="polypod live answers local requests only (Host header)\n")
        elif not any(hmac.compare_digest(t, token) for t in (request.query.get("token", ""),
                                                            request.cookies.get("polypod_token", ""))):
            raise web.HTTPForbidden(text="polypod live: token required (?token=... as printed by the command)\n")
        return await handler(request)

    async def index(request):
        resp = web.Response(text=page, content_type="text/html")
        if token is not None:     # the page's script and event requests carry it from here on
            resp.set_cookie("polypod_token", token, httponly=True, samesite="Strict")
        return resp

    async def plotly(request):
        return web.FileResponse(plotly_js, headers={"Cache-Control": "max-age=86400"})

    async def events(request):
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"})
        await resp.prepare(request)
        q: asyncio.Queue = asyncio.Queue(maxsize=1000)
        hub.clients.add(q)
        try:
            await resp.write(f"data: {hub.backlog()}\n\n".encode())
            while True:
                try:
                    text = await asyncio.wait_for(q.get(), timeout=15.0)
                except asyncio.TimeoutError:
                    await resp.write(b": keep-alive\n\n")
                    continue
                if text is None:
                    break
                await resp.write(f"data: {text}\n\n".encode())
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        finally:
            hub.clients.discard(q)
        return resp

    app = web.Application(middlewares=[guard])
    app.router.add_get("/", index)
    app.router.add_get("/plotly.min.js", plotly)
    app.router.add_get("/events", events)
    return app


def _plotly_js():
    path = resources.files("plotly").joinpath("package_data", "plotly.min.js")
    if not path.is_file():
        raise ValueError(f"{_install_hint()} (plotly.min.js not found in the plotly package)")
    return path


def check_bind(bind: str) -> bool:
    """True when `bind` is a loopback address; one-line error when it is no address."""
    if bind == "localhost":
        return True
    try:
        return ipaddress.ip_address(bind).is_loopback
    except ValueError:
        raise ValueError(f"--bind {bind!r}: give an IP address, e.g. 127.0.0.1 or 0.0.0.0") from None


async def serve(args, token: str | None) -> None:
    from aiohttp import web
    hub = Hub()
    runner = web.AppRunner(make_app(hub, token, args.port), shutdown_timeout=1.0)
    await runner.setup()
    loop = asyncio.get_running_loop()
    try:
        transport, _ = await loop.create_datagram_endpoint(lambda: _Udp(hub), local_addr=("127.0.0.1", args.from_port))
    except OSError as e:
        raise OSError(f"cannot listen on UDP 127.0.0.1:{args.from_port} ({e.strerror}); is another "
                      f"polypod live running? choose --from-port (and polypod run --live-port)") from None
    site = web.TCPSite(runner, args.bind, args.port)
    try:
        await site.start()
    except OSError as e:
        transport.close()
        raise OSError(f"cannot serve on {args.bind}:{args.port} ({e.strerror}); choose --port") from None
    host = f"[{args.bind}]" if ":" in args.bind else args.bind
    url = f"http://{host}:{args.port}/" + (f"?token={token}" if token else "")
    print(f"polypod live: {url} (read-only; state from UDP 127.0.0.1:{args.from_port})", flush=True)
    if token:
        print(f"token: {token}", flush=True)
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    transport.close()
    for q in list(hub.clients):
        if not q.full():
            q.put_nowait(None)
    await runner.cleanup()


def live(args) -> int:
    try:
        import aiohttp  # noqa: F401
        import plotly  # noqa: F401
    except ImportError:
        raise ValueError(_install_hint()) from None
    for name, port in (("--port", args.port), ("--from-port", args.from_port)):
        if not 1 <= port <= 65535:
            raise ValueError(f"{name} {port}: give 1..65535")
    token = None if check_bind(args.bind) else secrets.token_urlsafe(18)
    asyncio.run(serve(args, token))
    return 0
