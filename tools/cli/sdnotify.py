"""systemd notifications (sd_notify) without libsystemd: one datagram per message.

systemd gives a Type=notify service the address of its notification socket in
$NOTIFY_SOCKET (a path, or '@name' for an abstract socket) and, with WatchdogSec=,
the watchdog interval in $WATCHDOG_USEC. Outside systemd neither is set and every
method here does nothing, so `polypod run` behaves the same from a shell.

The firmware loop calls `watchdog()` on every tick that kept its deadline; this
class sends WATCHDOG=1 only once per half interval (what sd_watchdog_enabled(3)
recommends), so a 100 Hz loop does not send systemd 100 datagrams a second.
"""
from __future__ import annotations

import os
import socket
import time
from typing import Callable, Mapping


class Notifier:
    def __init__(self, address: str | None, watchdog_usec: int | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.address = address or None
        self.watchdog_interval_s = watchdog_usec / 1e6 if watchdog_usec else None
        self.clock = clock
        self.last_error: str | None = None  # kept, never raised: a lost message must not stop the robot
        self._last_feed_s: float | None = None
        self._sock: socket.socket | None = None

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> "Notifier":
        """The notifier systemd asked for; a no-op one when NOTIFY_SOCKET is unset."""
        env = os.environ if environ is None else environ
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        # WATCHDOG_PID names the process that must feed; another process (a child
        # that inherited the variables) must not.
        mine = not pid or (pid.isdigit() and int(pid) == os.getpid())
        watchdog = int(usec) if usec.isdigit() and int(usec) > 0 and mine else None
        return cls(env.get("NOTIFY_SOCKET") or None, watchdog, clock)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    @property
    def feed_interval_s(self) -> float | None:
        """How often the watchdog is fed: half the interval systemd enforces."""
        return self.watchdog_interval_s / 2 if self.watchdog_interval_s else None

    # ------------------------------------------------------------ the four messages
    def ready(self) -> None:
        self.send("READY=1")

    def watchdog(self) -> None:
        if self.feed_interval_s is None:
            return
        now = self.clock()
        if self._last_feed_s is not None and now - self._last_feed_s < self.feed_interval_s:
            return
        if self.send("WATCHDOG=1"):
            self._last_feed_s = now

    def stopping(self) -> None:
        self.send("STOPPING=1")

    def status(self, text: str) -> None:
        # One message line: a newline would start a new (bogus) assignment.
        self.send("STATUS=" + " ".join(str(text).split()))

    # ------------------------------------------------------------ transport
    def send(self, message: str) -> bool:
        """Send one message; True if it went out (always False when disabled)."""
        if self.address is None:
            return False
        target = self.address
        if target.startswith("@"):
            target = "\0" + target[1:]  # abstract namespace: leading NUL byte
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(message.encode("utf-8"), target)
            return True
        except OSError as e:
            self.last_error = f"{self.address}: {e.strerror or e}"
            return False

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
