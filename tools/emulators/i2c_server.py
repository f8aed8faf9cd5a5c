"""MPR121 models served on a Unix-domain socket: the I2C stand-in of `polypod emulate`.

The protocol (one JSON object a line each way) is the one hal/i2c_socket.py speaks,
written here again from its description and sharing no code with it. A transfer to
an address no model has is a NACK (errno 121), as on a real bus; a model's own
OSError (unplugged, a glitch) goes back as its errno.
"""
from __future__ import annotations

import errno
import json
import os
import socket
import stat
import threading

from polypod.emulators import serve_promptly


class I2CSocketServer:
    """Context manager: `with I2CSocketServer(path, {0x5A: model}) as srv:` serves until exit.
    `before(op)`, if given, runs before each transfer (e.g. to refresh the counts)."""

    def __init__(self, path: str, models: dict, before=None):
        self.path, self.models, self.before = str(path), models, before
        self.lock = threading.Lock()
        self.transfers = 0
        self._sock = None
        self._stop = threading.Event()

    def __enter__(self) -> "I2CSocketServer":
        self._clear_the_way()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(self.path)
        st = os.stat(self.path)
        self._mine = (st.st_dev, st.st_ino)       # at the stop, only this socket is removed
        self._sock.listen(8)
        self._sock.settimeout(0.2)
        threading.Thread(target=self._accept, name="i2c-server", daemon=True).start()
        return self

    def _clear_the_way(self) -> None:
        """Only a socket nobody serves any more (a crashed emulator's) is removed: a file of
        the user's, or the socket another emulator still serves, is refused."""
        if not os.path.lexists(self.path):
            return
        if not stat.S_ISSOCK(os.lstat(self.path).st_mode):
            raise ValueError(f"{self.path} exists and is not an emulator's socket (is it yours?): polypod emulate "
                             "removes nothing it did not make; give another --dir")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(self.path)
        except OSError:
            os.unlink(self.path)                  # nobody listens: what a crashed emulator left
            return
        finally:
            probe.close()
        raise ValueError(f"{self.path}: another polypod emulate serves this folder: stop it, or give another --dir")

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._sock.close()
        try:
            st = os.lstat(self.path)
            if (st.st_dev, st.st_ino) == self._mine:
                os.unlink(self.path)
        except FileNotFoundError:
            pass

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn) -> None:
        serve_promptly()
        with conn, conn.makefile("rwb") as f:
            for line in f:
                try:
                    reply = self.handle(json.loads(line))
                except (ValueError, KeyError, TypeError):
                    reply = {"errno": errno.EINVAL}
                try:
                    f.write(json.dumps(reply).encode() + b"\n")
                    f.flush()
                except OSError:
                    return

    def handle(self, req: dict) -> dict:
        with self.lock:
            self.transfers += 1
            if self.before:
                self.before(req["op"])
            chip = self.models.get(req["addr"])
            if chip is None:
                return {"errno": errno.EREMOTEIO}     # nobody ACKs the address
            try:
                if req["op"] == "read_byte":
                    return {"value": chip.read(req["reg"])}
                if req["op"] == "write_byte":
                    chip.write(req["reg"], req["value"])
                    return {}
                if req["op"] == "read_block":
                    if not 0 < req["length"] <= 32:
                        return {"errno": errno.EINVAL}
                    return {"data": chip.read_block(req["reg"], req["length"])}
                if req["op"] == "write_block":
                    data = req["data"]
                    if not (isinstance(data, list) and 0 < len(data) <= 32 and all(type(v) is int and 0 <= v <= 255
                                                                                  for v in data)):
                        return {"errno": errno.EINVAL}
                    if hasattr(chip, "write_block"):
                        chip.write_block(req["reg"], data)
                    else:
                        for k, v in enumerate(data):
                            chip.write(req["reg"] + k, v)
                    return {}
            except OSError as e:
                return {"errno": e.errno or errno.EIO}
            return {"errno": errno.EINVAL}
