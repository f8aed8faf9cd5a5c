"""`polypod live`: a read-only web page for a running `polypod run`.

The run serves its records on a Unix socket (firmware/publish.py): under systemd the
service's /run/polypod/live.sock, which members of the group polypod may read;
otherwise the user's own runtime folder. This command connects to the first of those
that answers (or --from PATH), reconnects when the run restarts, keeps the last cycles
and snapshots (live_hub.py) and pushes every record to the open pages by server-sent
events. The server has GET routes only and sends nothing to the run: nothing on the
page can move the robot.

Binds 127.0.0.1 by default (and then answers only requests naming a local host, so
another site cannot reach it through DNS rebinding). Another address only with
--bind, and then every request needs the token the command prints. Server: aiohttp;
plots: plotly.js from the plotly package, served from here (no CDN, no build step):
`pip install 'polypod[live]'`.

With --foxglove the same records go out over the Foxglove WebSocket protocol instead
(foxglove-sdk, `pip install 'polypod[foxglove]'`), on the channels of an MCAP recording
(polypod.record) at the live rate, with the robot's URDF for the 3D panel. The server
advertises no client publishing, services or parameters: nothing a client sends reaches
the run. The protocol has no token: another address than a loopback one (--bind) is
served with a warning that anyone who reaches it can watch.
"""
from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import math
import secrets
import signal
import socket
import struct
import sys
import time
from importlib import resources

from polypod.cli.common import add_log_options, log_level, number
from polypod.firmware.publish import MAX_MESSAGE_BYTES, SERVICE_SOCKET, default_socket_path
from polypod.live_gate import Gate, peer_refusal
from polypod.live_hub import MAX_CLIENTS, Client, Hub, log
from polypod.record import HEALTH_PERIOD_S

WRITE_TIMEOUT_S = 10.0       # a page that takes no data this long is closed
RECONNECT_S = 0.5
HEALTH_PERIOD_NS = round(HEALTH_PERIOD_S * 1e9)   # /diagnostics at most this often, as a recording has them


def _install_hint() -> str:
    from polypod import install_hint
    return f"the live page needs aiohttp and plotly: {install_hint('live')}"


def register(sub) -> None:
    p = sub.add_parser("live", help="serve a read-only live page of a running polypod run",
                       description="Serve a read-only web page of a running `polypod run` (robot, simulator or "
                                   "service): contact map, gamma and A_v, joints and their tracking error, servo "
                                   "health, loop timing, faults.")
    p.add_argument("--port", type=number(1, 65535, integer=True), default=8080,
                   help="HTTP port of the page, 1..65535 (default 8080)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1); any other address requires the printed token "
                        "(with --foxglove, which has no token: a warning)")
    p.add_argument("--from", dest="sources", action="append", default=None, metavar="PATH",
                   help="the run's live socket (polypod run --live-socket); default: the service's "
                        f"{SERVICE_SOCKET}, then this user's {default_socket_path()}")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the run over the Foxglove WebSocket protocol instead of the page (open "
                        "ws://127.0.0.1:8765 in Foxglove; the channels of run --record and the URDF for the 3D "
                        "panel; the foxglove extra)")
    p.add_argument("--foxglove-port", type=number(1, 65535, integer=True), default=8765, metavar="N",
                   help="WebSocket port of --foxglove, 1..65535 (default 8765, Foxglove's)")
    add_log_options(p, "only errors on stderr (default: warnings too)")
    p.set_defaults(func=live)


def sources(args) -> list[str]:
    return args.sources or list(dict.fromkeys([SERVICE_SOCKET, default_socket_path()]))


def trusted_uids() -> set[int]:
    """Whose run this page may show: this user's, root's and the service user's (`polypod`)."""
    import os
    import pwd
    uids = {os.getuid(), 0}
    try:
        uids.add(pwd.getpwnam("polypod").pw_uid)
    except KeyError:
        pass
    return uids


def untrusted_peer(sock) -> str:
    """Why the process serving a connected live socket is not one to listen to, or "": a
    socket in a folder another local user could create (/tmp/polypod-UID) must not let that
    user feed the operator's page (the run itself refuses such a folder)."""
    pid, uid, _ = struct.unpack("3i", sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i")))
    if uid in trusted_uids():
        return ""
    return f"it is served by user ID {uid} (process {pid}), not by you, root or the polypod service"


async def follow(hub: Hub, paths: list[str]) -> None:
    """Read the first run that answers; when it ends, wait for the next one."""
    loop = asyncio.get_running_loop()
    ignored: set[str] = set()
    while True:
        sock = None
        for path in paths:
            candidate = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_NONBLOCK)
            try:
                await loop.sock_connect(candidate, path)
            except OSError:
                candidate.close()
                continue
            why = untrusted_peer(candidate)
            if not why:
                sock = candidate
                break
            candidate.close()
            if path not in ignored:
                ignored.add(path)
                log.warning("polypod live: ignoring %s: %s", path, why)
        if sock is None:
            await asyncio.sleep(RECONNECT_S)
            continue
        try:
            while True:
                data = await loop.sock_recv(sock, MAX_MESSAGE_BYTES + 1)
                if not data:          # the run ended
                    break
                hub.message(data)
        except OSError:
            pass
        finally:
            sock.close()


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
            why = peer_refusal(request.transport.get_extra_info("peername") if request.transport else None, port)
            if why:                           # another local user: the run's socket would refuse them too
                raise web.HTTPForbidden(text=f"polypod live: {why}\n")
        elif not any(hmac.compare_digest(t.encode("utf-8", "replace"), token.encode())
                     for t in (request.query.get("token", ""), request.cookies.get("polypod_token", ""))):
            raise web.HTTPUnauthorized(text="polypod live: token required (?token=... as printed by the command)\n")
        return await handler(request)

    async def index(request):
        resp = web.Response(text=page, content_type="text/html")
        if token is not None:     # the page's script and event requests carry it from here on
            resp.set_cookie("polypod_token", token, httponly=True, samesite="Strict")
        return resp

    async def plotly(request):
        return web.FileResponse(plotly_js, headers={"Cache-Control": "max-age=86400"})

    async def events(request):
        if len(hub.clients) >= MAX_CLIENTS:
            raise web.HTTPServiceUnavailable(text=f"polypod live: {MAX_CLIENTS} pages are open already\n")
        resp = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-cache"})
        await resp.prepare(request)
        client = Client()
        client.put(hub.backlog())
        hub.clients.add(client)
        try:
            while not client.closed:
                text = client.take()
                if text is None:
                    try:
                        await asyncio.wait_for(client.ready.wait(), timeout=15.0)
                    except asyncio.TimeoutError:
                        await asyncio.wait_for(resp.write(b": keep-alive\n\n"), WRITE_TIMEOUT_S)
                    continue
                # a page that does not take its data is closed, never waited on for long
                await asyncio.wait_for(resp.write(f"data: {text}\n\n".encode()), WRITE_TIMEOUT_S)
        except (ConnectionResetError, asyncio.CancelledError, asyncio.TimeoutError):
            pass
        finally:
            hub.clients.discard(client)
            client.close()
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


class OneLineErrors(logging.Filter):
    """aiohttp logs a request it cannot parse (a header line over 8190 bytes, say) with a
    traceback, once per request: here it is one line, the request refused all the same."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and record.exc_info[1] is not None:
            e = record.exc_info[1]
            text = " ".join(str(e).split())
            record.msg, record.args = f"polypod live: refused a request: {type(e).__name__}: {text[:200]}", ()
            record.exc_info = record.exc_text = None
        return True


async def serve(args, token: str | None) -> None:
    from aiohttp import web
    logging.getLogger("aiohttp.server").addFilter(OneLineErrors())
    hub = Hub()
    runner = web.AppRunner(make_app(hub, token, args.port), shutdown_timeout=1.0)
    await runner.setup()
    loop = asyncio.get_running_loop()
    site = web.TCPSite(runner, args.bind, args.port)
    try:
        await site.start()
    except OSError as e:
        raise OSError(f"cannot serve on {args.bind}:{args.port} ({e.strerror}); choose --port") from None
    paths = sources(args)
    reader = asyncio.create_task(follow(hub, paths))
    host = f"[{args.bind}]" if ":" in args.bind else args.bind
    url = f"http://{host}:{args.port}/" + (f"?token={token}" if token else "")
    print(f"polypod live: {url} (read-only; state from {' or '.join(paths)})", flush=True)
    if token:
        print(f"token: {token}", flush=True)
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    reader.cancel()
    for client in list(hub.clients):
        client.close()
    await runner.cleanup()


class FoxgloveBridge:
    """Stands where a page would in the Hub: each record of the run, checked by the Hub,
    goes out on the channels of an MCAP recording (polypod.record.Channels) at the live rate."""

    closed = False                 # a page's attribute the Hub reads

    def __init__(self, context):
        self.context = context
        self.channels = None           # for the run's board, from its header
        self._board = None             # which board that is
        self.out: dict = {}            # topic -> foxglove.Channel
        self.description_wanted = False
        self._last_warn = -math.inf
        self._last_health = -math.inf

    def put(self, text: str) -> None:
        rec = json.loads(text)
        kind, now = rec["type"], time.time_ns()
        try:
            if kind == "header":
                self._advertise(rec)
                self._log(now, logging.INFO, f"run of {rec['board']} ({rec.get('backend', 'backend n/a')}), "
                                             f"controller {rec['controller']}")
                return
            if self.channels is None:
                return
            if self.description_wanted and "/robot_description" in self.out:   # the robot's model, latched
                self.description_wanted = False
                self._send("/robot_description", now, self.channels.robot_description())
                self._send("/tf_static", now, self.channels.tf_static(now))
            if kind == "state":
                self._state(rec, now)
            elif kind == "cycle":
                self._send("/cycle", now, self.channels.cycle({k: v for k, v in rec.items() if k != "type"}))
            elif kind == "event":
                self._log(now, logging.ERROR, f"safe stop: {rec.get('message', rec['kind'])}")
            elif kind == "summary":
                self._log(now, logging.INFO, f"stopped: {rec['stop_reason']} after {rec['cycles']} cycles "
                                             f"(exit {rec['exit_code']})")
        except (struct.error, TypeError, ValueError) as e:     # lists of other lengths or joints than a board's
            if now - self._last_warn >= 1e9:
                log.warning("polypod live: a %s record does not fit the run's header (%s); dropped", kind, e)
                self._last_warn = now

    def _state(self, rec: dict, now: int) -> None:
        from polypod.firmware.runtime import _event_line
        ch, nan, t = self.channels, math.nan, rec["t_s"]
        goal, present = rec["goal_deg"], [nan if p is None else p for p in rec["present_deg"]]
        ages = [nan if a is None else a for a in rec.get("present_age_s", [None] * ch.n_joints)]
        counts = [nan if c is None else c for c in rec.get("counts", [None] * ch.n_legs)]
        late = rec.get("lateness_ms")
        self._send("/joints", now, ch.joints(t, goal, present, ages))
        self._send("/contacts", now, ch.contacts(t, counts, rec["contact"], rec["stance"]))
        self._send("/loop", now, ch.loop(t, rec["a_v_deg"], rec["a_v_target_deg"], nan if late is None else late,
                                         rec["overruns"], rec["missed_periods"]))
        angles = [math.radians(g if math.isnan(p) else p) for g, p in zip(goal, present)]   # not read yet: the goal
        self._send("/joint_states", now, ch.joint_states(now, angles))
        if rec.get("pose"):
            self._send("/tf", now, ch.tf(now, rec["pose"]))
        if rec.get("health") and now - self._last_health >= HEALTH_PERIOD_NS:
            data = ch.diagnostics(now, rec["health"])
            if data is not None:
                self._last_health = now
                self._send("/diagnostics", now, data)
        for ev in rec.get("events", ()):
            self._log(now, logging.WARNING, _event_line(ev))

    def _advertise(self, header: dict) -> None:
        """The run's channels, made anew when a run of another board starts."""
        import foxglove
        from polypod.record import Channels
        board = (header["board"], _board_path(header), header["joints"], header["legs"])
        if self.channels is not None and board == self._board:     # the same robot again (a restart)
            self.description_wanted = True
            return
        for channel in self.out.values():
            channel.close()
        self.channels, self.out, self._board = None, {}, None
        self.channels = Channels(header["joints"], header["legs"], _urdf(header))
        self._board = board
        self.out = {topic: foxglove.Channel(topic, schema=foxglove.Schema(name=name, encoding=schema_encoding,
                                                                           data=text.encode()),
                                            message_encoding=encoding, context=self.context)
                    for topic, (name, schema_encoding, text, encoding) in self.channels.specs.items()}
        self.description_wanted = True

    def _send(self, topic: str, t_ns: int, data: bytes) -> None:
        self.out[topic].log(data, log_time=t_ns)

    def _log(self, t_ns: int, levelno: int, message: str) -> None:
        if self.channels is not None:
            self._send("/log", t_ns, self.channels.log(t_ns, levelno, message))


def _board_path(header: dict) -> str | None:
    """The header's board file, if it names one as text (anything else: the board's name serves)."""
    path = header.get("board_path")
    return path if isinstance(path, str) and path else None


def _urdf(header: dict) -> str | None:
    """The run's robot model from its board file (the header names it), or None, said once."""
    from polypod import boards
    from polypod.sim.urdf import build_urdf
    spec = _board_path(header) or header["board"]
    try:
        board = boards.load_board(spec)
    except (boards.BoardError, OSError, ValueError) as e:
        log.warning("polypod live: no robot model for the 3D panel: board %s cannot be read (%s)", spec, e)
        return None
    if list(board.joint_names) != list(header["joints"]):
        log.warning("polypod live: no robot model for the 3D panel: board %s has other joints than the run", spec)
        return None
    return build_urdf(board)


async def serve_foxglove(args) -> None:
    import foxglove
    loopback = check_bind(args.bind)
    from foxglove.websocket import ServerListener
    context = foxglove.Context()
    bridge = FoxgloveBridge(context)

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:    # the server's thread: a flag only
            if channel.topic in ("/robot_description", "/tf_static"):   # the model goes to whoever asks
                bridge.description_wanted = True

    # the SDK's server on a loopback port of its own, behind polypod's gate on the port the
    # user asked for: the SDK takes any Origin and any local user (live_gate)
    server = foxglove.start_server(name="polypod", host="127.0.0.1", port=0, context=context,
                                   server_listener=Listener())
    gate = Gate(server.port, log=log)
    try:
        port = await gate.start(args.bind, args.foxglove_port)
    except OSError as e:
        server.stop()
        raise OSError(f"cannot serve Foxglove on {args.bind}:{args.foxglove_port} ({e.strerror or e}); choose "
                      "--foxglove-port") from None
    hub = Hub()
    hub.clients.add(bridge)
    paths = sources(args)
    reader = asyncio.create_task(follow(hub, paths))
    host = f"[{args.bind}]" if ":" in args.bind else args.bind
    print(f"polypod live: ws://{host}:{port} for Foxglove (read-only; state from {' or '.join(paths)})",
          flush=True)
    from urllib.parse import quote
    print("open it in Foxglove (Open connection, or this link): "
          f"https://app.foxglove.dev?ds=foxglove-websocket&ds.url={quote(f'ws://{host}:{port}', safe='')}", flush=True)
    from polypod.record_views import shipped_layout_path
    print(f"layout: {shipped_layout_path()} (Layouts, Import from file; another board's: polypod record layout)",
          flush=True)
    if not loopback:
        print(f"polypod live: warning: the Foxglove protocol has no token; anyone who reaches {args.bind} can "
              "watch the run (nothing they send reaches it)", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    reader.cancel()
    gate.close()
    server.stop()


def live(args) -> int:
    handler = logging.StreamHandler(sys.stderr)          # polypod live's lines as they are, no level prefix
    handler.setFormatter(logging.Formatter("%(message)s"))
    log.handlers[:] = [handler]
    log.propagate = False
    log.setLevel(log_level(args, default="warning", quiet="error").upper())
    if args.foxglove:
        try:
            import foxglove  # noqa: F401
        except ImportError:
            from polypod.record import install_hint
            raise ValueError(install_hint()) from None
        asyncio.run(serve_foxglove(args))
        return 0
    try:
        import aiohttp  # noqa: F401
        import plotly  # noqa: F401
    except ImportError:
        raise ValueError(_install_hint()) from None
    token = None if check_bind(args.bind) else secrets.token_urlsafe(18)
    asyncio.run(serve(args, token))
    return 0
