"""Live state for `polypod live`: the run serves its records on a Unix socket, never waited on.

The run listens on a SOCK_SEQPACKET socket (one JSON record a message) in a folder
only its user can write: under systemd the service's RuntimeDirectory (/run/polypod,
which the unit makes group-readable), else the user's own runtime folder. So no other
user can stand in for the run or feed the page, and no IP socket is needed (the
service's sandbox allows AF_UNIX only). `polypod live` connects as a client; a page
opened mid-run first gets the run's header.

The runtime asks `due(k)` once a tick (one integer comparison) and, a few times a
second, sends a state snapshot, accepting new clients then; the telemetry forwards
its header, cycle records, faults and summary as they are written; HAL events go out
with the next snapshot. Every send is non-blocking: a message a client has no room
for is dropped for that client (counted), and a client that keeps no room is closed.
Nothing is ever read from a client: the page cannot talk back.
"""
from __future__ import annotations

import json
import os
import socket
import stat
from pathlib import Path

from polypod.firmware.telemetry import _clean

SOCKET_NAME = "live.sock"
SERVICE_SOCKET = "/run/polypod/" + SOCKET_NAME   # polypod.service's RuntimeDirectory
STATE_HZ = 5.0
MAX_MESSAGE_BYTES = 60000
MAX_QUEUED_EVENTS = 50
MAX_CLIENTS = 8
CLIENT_SNDBUF_BYTES = 1 << 20
DROP_CLIENT_AFTER = 25           # consecutive messages with no room: 5 s of state at 5 Hz


class PublishError(OSError):
    """The live socket cannot be opened: one line, said once; the run walks without it."""


def default_socket_path(environ=None) -> str:
    """Where a run serves its live state: the service's RuntimeDirectory, else
    $XDG_RUNTIME_DIR/polypod, else /tmp/polypod-UID."""
    env = os.environ if environ is None else environ
    runtime = env.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if runtime:
        return os.path.join(runtime, SOCKET_NAME)
    xdg = env.get("XDG_RUNTIME_DIR", "")
    base = os.path.join(xdg, "polypod") if xdg else f"/tmp/polypod-{os.getuid()}"
    return os.path.join(base, SOCKET_NAME)


def _own_folder(folder: Path) -> None:
    """Create `folder` (0700) if missing; refuse one another user could write into."""
    try:
        folder.mkdir(mode=0o700, parents=False, exist_ok=True)
        st = os.lstat(folder)
    except OSError as e:
        raise PublishError(f"live state: cannot make {folder} ({e.strerror})") from None
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o022:
        raise PublishError(f"live state: {folder} is not a folder of this user's that only it can write "
                           "(another user could stand in for the run); remove it or give --live-socket PATH")


class Publisher:
    def __init__(self, path: str, state_hz: float = STATE_HZ, log=None):
        """`log`: where a record too large to serve is said (once a kind)."""
        self.path = str(path)
        self.state_hz = state_hz
        self.log = log
        self.oversized: set[str] = set()
        self.every_ticks = 1
        self.next_k = 0
        self.sent = self.dropped = 0
        self._events: list[dict] = []
        self._clients: dict[socket.socket, int] = {}     # client -> consecutive drops
        self._header: bytes | None = None
        folder = Path(self.path).parent
        _own_folder(folder)
        if os.path.lexists(self.path):
            self._remove_stale()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_NONBLOCK | socket.SOCK_CLOEXEC)
        try:
            self._sock.bind(self.path)
            # the folder decides who reaches it (the service's: its group); the socket itself
            # is connectable by the folder's readers
            os.chmod(self.path, 0o660)
            self._sock.listen(MAX_CLIENTS)
            self._inode = os.stat(self.path).st_ino
        except OSError as e:
            self._sock.close()
            raise PublishError(f"live state: cannot listen on {self.path} ({e.strerror})") from None

    def _remove_stale(self) -> None:
        """A socket left by a run that died is removed; one a run still serves is not taken."""
        if not stat.S_ISSOCK(os.lstat(self.path).st_mode):
            raise PublishError(f"live state: {self.path} exists and is not a socket; remove it or give "
                               "--live-socket PATH")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            probe.connect(self.path)
        except OSError:
            os.unlink(self.path)
            return
        finally:
            probe.close()
        raise PublishError(f"live state: another run is serving {self.path}; give this one --live-socket PATH "
                           "(or off)")

    # ------------------------------------------------------------ the runtime's side
    def start(self, rate_hz: float) -> None:
        """The loop's rate: a snapshot every this many ticks."""
        self.every_ticks = max(1, round(rate_hz / self.state_hz))
        self.next_k = 0

    def due(self, k: int) -> bool:
        return k >= self.next_k

    def state(self, k: int, snapshot: dict) -> None:
        self.next_k = k + self.every_ticks
        self._accept()
        if self._events:
            snapshot["events"], self._events = self._events, []
        self.send("state", snapshot)

    def event(self, ev: dict) -> None:
        if len(self._events) < MAX_QUEUED_EVENTS:
            self._events.append(ev)

    def send(self, kind: str, record: dict) -> None:
        rec = {"type": kind, **record}
        try:
            data = json.dumps(rec, separators=(",", ":"), allow_nan=False).encode()
        except ValueError:          # a NaN or inf somewhere: JSON has none, they go as null
            data = json.dumps(_clean(rec), separators=(",", ":")).encode()
        if len(data) > MAX_MESSAGE_BYTES:
            self.dropped += 1
            if kind not in self.oversized:       # said once a kind: the page and Foxglove miss it
                self.oversized.add(kind)
                if self.log:
                    self.log.warning("live state: a %s record of %d bytes is over the %d a message carries: not "
                                     "served (the telemetry and the recording keep it)", kind, len(data),
                                     MAX_MESSAGE_BYTES)
            return
        if kind == "header":
            self._header = data
        for client in list(self._clients):
            self._send_to(client, data)

    # ------------------------------------------------------------ clients
    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._sock.accept()
            except OSError:          # none waiting (BlockingIOError), or the listener is gone
                return
            if len(self._clients) >= MAX_CLIENTS:
                # the newest page wins: clients that connect and wait (never reading) must
                # not lock the operator's page out of the run
                self._close_client(next(iter(self._clients)))
            client.setblocking(False)
            try:
                client.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, CLIENT_SNDBUF_BYTES)
                client.shutdown(socket.SHUT_RD)      # nothing is ever read from a page
            except OSError:
                pass
            self._clients[client] = 0
            if self._header is not None:
                self._send_to(client, self._header)

    def _send_to(self, client: socket.socket, data: bytes) -> None:
        try:
            client.send(data)
            self._clients[client] = 0
            self.sent += 1
        except BlockingIOError:      # no room: this client misses this message
            self.dropped += 1
            self._clients[client] += 1
            if self._clients[client] >= DROP_CLIENT_AFTER:
                self._close_client(client)
        except OSError:              # the client went away
            self._close_client(client)

    def _close_client(self, client: socket.socket) -> None:
        self._clients.pop(client, None)
        client.close()

    @property
    def clients(self) -> int:
        return len(self._clients)

    def close(self) -> None:
        for client in list(self._clients):
            self._close_client(client)
        self._sock.close()
        try:                          # remove the socket only if it is still this run's
            if os.stat(self.path).st_ino == self._inode:
                os.unlink(self.path)
        except OSError:
            pass
