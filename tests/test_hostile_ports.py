"""A port that is no Dynamixel bus, scanned: one that echoes what it is sent (a loopback,
TX wired to RX, a half-duplex adapter in echo mode) and one that answers every packet
with noise. Neither may be listed as servos (hostile input 7): the scan says what the
port is and lists nothing."""
import os
import pty
import random
import select
import threading
import tty

import pytest

from polypod.cli import main


class FakeLine:
    """A pseudo-terminal whose other end echoes every byte, or answers with noise."""

    def __init__(self, kind: str):
        self.kind, self.rng = kind, random.Random(3)
        self.master, slave = pty.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave = slave
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        os.close(self.master)
        os.close(self._slave)

    def _serve(self):
        while not self._stop.is_set():
            if not select.select([self.master], [], [], 0.05)[0]:
                continue
            try:
                data = os.read(self.master, 1024)
            except OSError:
                return
            if self.kind == "echo":
                os.write(self.master, data)
            else:                                   # noise: as many bytes, never a valid packet
                os.write(self.master, bytes(self.rng.choice(range(0x00, 0xFE)) for _ in data))


@pytest.mark.parametrize("kind, says", [
    ("echo", "the port echoes what it sends"),
    ("noise", "with bytes that make no reply: another device, or noise on the line, not servos"),
])
def test_a_port_that_is_no_bus_lists_no_servo(kind, says, capsys):
    with FakeLine(kind) as line:
        code = main(["calibrate", "scan", "--port", line.path, "--baud", "1000000", "--protocol", "1",
                     "--max-id", "15", "--timeout-ms", "5"])
    out = capsys.readouterr().out
    assert code == 1 and says in out and "nothing listed" in out, out
    assert "model 512" not in out and "  ?" not in out
