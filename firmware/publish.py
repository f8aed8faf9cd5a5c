"""Live state for `polypod live`: JSON datagrams to a local UDP port, never waited on.

The runtime asks `due(k)` once a tick (one integer comparison) and, a few times a
second, sends a state snapshot; the telemetry forwards its header, cycle records,
faults and summary as they are written; HAL events are queued and go out with the
next snapshot. Every send is one non-blocking `sendto` on 127.0.0.1: with nobody
listening the kernel drops the datagram, with a full socket buffer it is dropped
here (counted). Nothing is ever read from the socket: the page cannot talk back.
"""
from __future__ import annotations

import json
import socket

from polypod.firmware.telemetry import _clean

DEFAULT_PORT = 47600
STATE_HZ = 5.0
MAX_DATAGRAM_BYTES = 60000      # under UDP's 65507 on loopback
MAX_QUEUED_EVENTS = 50


class Publisher:
    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", state_hz: float = STATE_HZ):
        self.addr = (host, int(port))
        self.state_hz = state_hz
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.every_ticks = 1
        self.next_k = 0
        self.sent = self.dropped = 0
        self._events: list[dict] = []

    def start(self, rate_hz: float) -> None:
        """The loop's rate: a snapshot every this many ticks."""
        self.every_ticks = max(1, round(rate_hz / self.state_hz))
        self.next_k = 0

    def due(self, k: int) -> bool:
        return k >= self.next_k

    def state(self, k: int, snapshot: dict) -> None:
        self.next_k = k + self.every_ticks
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
        if len(data) > MAX_DATAGRAM_BYTES:
            self.dropped += 1
            return
        try:
            self._sock.sendto(data, self.addr)
            self.sent += 1
        except OSError:             # buffer full (BlockingIOError) or no route: never wait, never fail
            self.dropped += 1

    def close(self) -> None:
        self._sock.close()
