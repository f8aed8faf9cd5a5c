"""Who may watch a run served by `polypod live`: the rule of the run's own socket, on TCP.

The run's Unix socket lets in only its user (and, for the service, the group polypod);
the page and the Foxglove stream are TCP, where any local user could connect to a
loopback port. So on loopback a connection is let in only when the kernel says its
process is this user's or root's (Linux: the owner of the client's end, in
/proc/net/tcp and tcp6), and a browser's request only from an origin of the allow-list:
a page on some web site, open in the operator's browser, must not read the robot's
state. Off loopback the page asks for its printed token, and Foxglove, which has none,
is served behind the origin check with a warning.

The gate also lets in clients of the protocol's published name, `foxglove.websocket.v1`
(the official ws-protocol client, older Foxglove and Lichtblick builds): the SDK's server
speaks the same protocol under the name `foxglove.sdk.v1` and refuses the old name
(HTTP 400), so a client that offers only the old name has it renamed in its request, and
the server's answer renamed back.
"""
from __future__ import annotations

import asyncio
import ipaddress
import os

# The Foxglove web app, which a browser opens the WebSocket from; a native client (the
# desktop app, a script) sends no Origin at all.
FOXGLOVE_ORIGINS = ("https://app.foxglove.dev",)
HEAD_LIMIT_BYTES = 16384
SDK_PROTOCOL, PUBLISHED_PROTOCOL = "foxglove.sdk.v1", "foxglove.websocket.v1"


def _hex_port(field: str) -> tuple[str, int]:
    address, port = field.split(":")
    return address, int(port, 16)


def tcp_owner(client_port: int, server_port: int, proc: str = "/proc/net") -> int | None:
    """The user ID owning the client end (local port `client_port`, connected to local
    `server_port`) of a loopback TCP connection, from the kernel's tables; None if not found."""
    for name in ("tcp", "tcp6"):
        try:
            with open(os.path.join(proc, name)) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) < 8:
                continue
            (_, local), (_, remote) = _hex_port(cols[1]), _hex_port(cols[2])
            if local == client_port and remote == server_port:
                return int(cols[7])
    return None


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return host == "localhost"


def peer_refusal(peer, server_port: int) -> str:
    """Why a TCP peer may not watch, or "": on loopback, its process must be this user's
    or root's."""
    if not peer or not is_loopback(peer[0]):
        return ""
    uid = tcp_owner(peer[1], server_port)
    if uid in (os.getuid(), 0):
        return ""
    return (f"the connection comes from user ID {uid}, not from you or root; polypod live serves its own user "
            "here (give another user the page with --bind and its token)" if uid is not None else
            "the connection's user cannot be told (no /proc/net/tcp here); refused")


def origin_refusal(origin: str | None, allowed=FOXGLOVE_ORIGINS) -> str:
    """Why a browser request may not watch, or "": a request with an Origin must come from
    an allowed one (a native client sends none)."""
    if origin is None or origin in allowed:
        return ""
    return f"origin {origin[:100]!r} may not watch the run (allowed: {', '.join(allowed)}, or a client with no origin)"


class Gate:
    """A TCP front of the Foxglove SDK's server: it lets in only the peers and origins of the
    rule above, then passes bytes both ways untouched."""

    def __init__(self, upstream_port: int, allowed_origins=FOXGLOVE_ORIGINS, log=None):
        self.upstream_port, self.allowed, self.log = upstream_port, tuple(allowed_origins), log
        self.server = None
        self.refused = 0

    async def start(self, host: str, port: int) -> int:
        self.server = await asyncio.start_server(self._client, host, port)
        self.port = self.server.sockets[0].getsockname()[1]
        return self.port

    def close(self) -> None:
        if self.server is not None:
            self.server.close()

    async def _client(self, reader, writer) -> None:
        try:
            why = peer_refusal(writer.get_extra_info("peername"), self.port)
            head = b""
            if not why:
                head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), timeout=10)
                if len(head) > HEAD_LIMIT_BYTES:
                    why = "the request's head is too long"
                else:
                    why = origin_refusal(_header(head, "origin"), self.allowed)
            if why:
                self.refused += 1
                if self.log:
                    self.log.warning("polypod live: refused a Foxglove client: %s", why)
                body = f"polypod live: {why}\n".encode()
                writer.write(b"HTTP/1.1 403 Forbidden\r\nContent-Type: text/plain\r\nConnection: close\r\n"
                             + f"Content-Length: {len(body)}\r\n\r\n".encode() + body)
                await writer.drain()
                return
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.upstream_port)
            offered = [p.strip() for p in (_header(head, "sec-websocket-protocol") or "").split(",")]
            renamed = PUBLISHED_PROTOCOL in offered and SDK_PROTOCOL not in offered
            up_writer.write(_rename(head, PUBLISHED_PROTOCOL, SDK_PROTOCOL) if renamed else head)
            if renamed:
                answer = await asyncio.wait_for(up_reader.readuntil(b"\r\n\r\n"), timeout=10)
                writer.write(_rename(answer, SDK_PROTOCOL, PUBLISHED_PROTOCOL))
            await asyncio.gather(_pipe(reader, up_writer), _pipe(up_reader, writer))
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, asyncio.TimeoutError, ConnectionError,
                OSError):
            pass
        finally:
            writer.close()


def _header(head: bytes, name: str) -> str | None:
    for line in head.decode("latin-1").split("\r\n")[1:]:
        key, sep, value = line.partition(":")
        if sep and key.strip().lower() == name:
            return value.strip()
    return None


def _rename(head: bytes, old: str, new: str) -> bytes:
    """The head with the subprotocol `old` named `new` in its Sec-WebSocket-Protocol line."""
    lines = head.split(b"\r\n")
    for k, line in enumerate(lines):
        key, sep, value = line.partition(b":")
        if sep and key.strip().lower() == b"sec-websocket-protocol":
            lines[k] = key + b": " + value.strip().replace(old.encode(), new.encode())
    return b"\r\n".join(lines)


async def _pipe(reader, writer) -> None:
    try:
        while data := await reader.read(65536):
            writer.write(data)
            await writer.drain()
    finally:
        writer.close()
