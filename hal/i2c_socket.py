"""An I2C bus reached through a Unix-domain socket instead of /dev/i2c-N.

`polypod emulate` serves its MPR121 models on such a socket; a board whose
`sensors.i2c_bus` is the socket's path talks to them from any process, through the
same MPR121 driver. Every other bus (a number, a /dev path) goes to smbus2: this is
never the default.

One JSON object a line each way. Request: `{"op": "read_byte" | "write_byte" |
"read_block", "addr": A, "reg": R, "value": V | "length": N}`. Reply: `{"value": V}`,
`{"data": [...]}`, `{}` for a write, or `{"errno": E}` for a transfer the bus
refused (a NACK is errno 121), raised here as the OSError smbus2 would raise.
"""
from __future__ import annotations

import errno
import json
import os
import socket
import stat


def is_socket(path) -> bool:
    try:
        return isinstance(path, str) and stat.S_ISSOCK(os.stat(path).st_mode)
    except OSError:
        return False


class SocketI2CBus:
    """The part of smbus2.SMBus the MPR121 driver and doctor use."""

    def __init__(self, path: str, timeout_s: float = 1.0):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        try:
            self.sock.connect(path)
        except OSError:
            self.sock.close()
            raise
        self.reader = self.sock.makefile("rb")

    def _call(self, **request) -> dict:
        if self.sock is None:
            raise OSError(errno.EBADF, os.strerror(errno.EBADF))
        try:
            self.sock.sendall(json.dumps(request).encode() + b"\n")
            line = self.reader.readline()
        except OSError as e:     # the server went away or stalled: an I/O error, as a pulled cable
            raise OSError(errno.EIO, f"I2C socket {self.path}: {e}") from None
        if not line:
            raise OSError(errno.EIO, f"I2C socket {self.path} closed")
        reply = json.loads(line)
        if "errno" in reply:
            raise OSError(reply["errno"], os.strerror(reply["errno"]))
        return reply

    def read_byte_data(self, i2c_addr: int, register: int, force=None) -> int:
        return self._call(op="read_byte", addr=i2c_addr, reg=register)["value"]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force=None) -> None:
        self._call(op="write_byte", addr=i2c_addr, reg=register, value=value)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force=None) -> list[int]:
        return self._call(op="read_block", addr=i2c_addr, reg=register, length=length)["data"]

    def close(self) -> None:
        if self.sock is not None:
            self.reader.close()
            self.sock.close()
            self.sock = None
