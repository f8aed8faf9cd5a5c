"""An I2C bus reached through a Unix-domain socket instead of /dev/i2c-N.

`polypod emulate` serves its MPR121 models on such a socket; a board whose
`sensors.i2c_bus` is the socket's path talks to them from any process, through the
same MPR121 driver. Every other bus (a number, a /dev path) goes to smbus2: this is
never the default.

One JSON object a line each way. Request: `{"op": "read_byte" | "write_byte" |
"read_block" | "write_block", "addr": A, "reg": R, "value": V | "length": N | "data":
[...]}`. Reply: `{"value": V}`,
`{"data": [...]}`, `{}` for a write, or `{"errno": E}` for a transfer the bus
refused (a NACK is errno 121), raised here as the OSError smbus2 would raise.

Each transfer has a deadline (`timeout_s`, a few of the loop's periods, not a second)
and each reply line a size bound: a server that stalls or streams without newlines is
an I/O error, as a bus that hangs, never a loop held up or memory grown. After such an
error the connection is dropped (a late reply would answer the next request) and the
next transfer connects again.
"""
from __future__ import annotations

import errno
import json
import os
import socket
import stat
import struct
import time


def is_socket(path) -> bool:
    try:
        return isinstance(path, str) and stat.S_ISSOCK(os.stat(path).st_mode)
    except OSError:
        return False


# a block read of 13 registers takes about 2 ms on a 100 kHz bus; the emulator, a
# Python thread of another process, may be late by a few scheduling slices
TRANSFER_TIMEOUT_S = 0.1
MAX_REPLY_BYTES = 4096      # the longest reply, a 256-byte block, is about 1.3 kB


class SocketI2CBus:
    """The part of smbus2.SMBus the toe-sensor drivers and doctor use."""

    def __init__(self, path: str, timeout_s: float = TRANSFER_TIMEOUT_S):
        self.path = path
        self.timeout_s = timeout_s
        self.closed = False
        self.sock = None
        self._block_reads: dict[tuple[int, int, int], bytes] = {}
        self._connect()

    def _connect(self) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        # the deadline in the kernel (SO_RCVTIMEO): a blocking socket, so a transfer is
        # one send and one receive, without Python's poll() before each
        whole, frac = divmod(self.timeout_s, 1.0)
        limit = struct.pack("ll", int(whole), int(frac * 1e6))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, limit)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, limit)
        try:
            sock.connect(self.path)
        except OSError:
            sock.close()
            raise
        self.sock = sock

    def _drop(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _exchange(self, request: bytes) -> bytes:
        """Send one request line, return the reply line (without its newline check)."""
        if self.sock is None:
            self._connect()
        self.sock.sendall(request)
        deadline = time.monotonic() + self.timeout_s
        line = self.sock.recv(MAX_REPLY_BYTES)
        while line and not line.endswith(b"\n") and len(line) < MAX_REPLY_BYTES:
            if time.monotonic() > deadline:
                raise TimeoutError(errno.ETIMEDOUT, "timed out")
            more = self.sock.recv(MAX_REPLY_BYTES - len(line))
            if not more:
                break
            line += more
        return line

    def _call(self, **request) -> dict:
        return self._send(json.dumps(request).encode() + b"\n")

    def _send(self, request: bytes) -> dict:
        if self.closed:
            raise OSError(errno.EBADF, os.strerror(errno.EBADF))
        try:
            line = self._exchange(request)
        except OSError as e:     # the server went away or stalled: an I/O error, as a pulled cable
            self._drop()
            why = "timed out" if isinstance(e, (BlockingIOError, TimeoutError)) else e.strerror or e
            raise OSError(errno.EIO, f"I2C socket {self.path}: {why}") from None
        if not line.endswith(b"\n"):
            self._drop()
            raise OSError(errno.EIO, f"I2C socket {self.path}: " + ("closed" if not line else
                          f"a reply longer than {MAX_REPLY_BYTES} bytes"))
        try:
            reply = json.loads(line)
        except (ValueError, RecursionError):
            self._drop()
            raise OSError(errno.EIO, f"I2C socket {self.path}: a reply that is not JSON") from None
        if not isinstance(reply, dict):
            self._drop()
            raise OSError(errno.EIO, f"I2C socket {self.path}: a reply that is not an object")
        if "errno" in reply:
            code = reply["errno"] if type(reply["errno"]) is int else errno.EIO
            raise OSError(code, os.strerror(code))
        return reply

    def _field(self, reply: dict, key: str):
        value = reply.get(key)
        ok = type(value) is int if key == "value" else isinstance(value, list) and all(type(v) is int for v in value)
        if not ok:
            self._drop()
            raise OSError(errno.EIO, f"I2C socket {self.path}: a reply without its {key}")
        return value

    def read_byte_data(self, i2c_addr: int, register: int, force=None) -> int:
        return self._field(self._call(op="read_byte", addr=i2c_addr, reg=register), "value")

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force=None) -> None:
        self._call(op="write_byte", addr=i2c_addr, reg=register, value=value)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force=None) -> list[int]:
        request = self._block_reads.get((i2c_addr, register, length))
        if request is None:          # the loop asks the same each tick: encoded once
            request = self._block_reads[i2c_addr, register, length] = json.dumps(
                {"op": "read_block", "addr": i2c_addr, "reg": register, "length": length}).encode() + b"\n"
        return self._field(self._send(request), "data")

    def write_i2c_block_data(self, i2c_addr: int, register: int, data, force=None) -> None:
        self._call(op="write_block", addr=i2c_addr, reg=register, data=list(data))

    def close(self) -> None:
        self._drop()
        self.closed = True
