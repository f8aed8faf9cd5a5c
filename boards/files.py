"""The one rule for the files polypod writes, and the atomic writer that keeps it.

A file polypod writes is a regular file, written as itself: never through a link and
never a link replaced, never a device, a FIFO or a socket (a rename over /dev/null
would replace the system's /dev/null; a FIFO would hang the run), in a folder that
exists and may be written, checked before any work starts; a file it replaces keeps
its permissions but never set-user-ID, set-group-ID or sticky bits. `-` is standard
output where a command offers it. Every output option of the command line goes
through `check_output` at start (`polypod.cli.common.refuse_overwrite`), and every
whole-file write through `write_atomic`. Standard library only.
"""
from __future__ import annotations

import os
import stat
import sys
import tempfile
from pathlib import Path

STDOUT = "-"


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def output_problem(path: str | os.PathLike, stdout_ok: bool = False) -> str:
    """Why `path` cannot be written as a file polypod writes, or "" if it can."""
    text = os.fspath(path)
    if text == STDOUT:
        return "" if stdout_ok else "- (standard output) is not an output of this option: give a file path"
    if not text:
        return "an empty path: give a file path"
    if os.path.islink(text):
        return (f"{text} is a link: polypod writes a file as itself, never through a link nor over one; give "
                "the path of the file itself" + (" (or - for standard output)" if stdout_ok else ""))
    try:
        mode = os.stat(text).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as e:
        return f"{text}: {e.strerror or e}"
    if mode is not None and not stat.S_ISREG(mode):
        return (f"{text} is {_kind(mode)}, not a regular file: polypod writes regular files only; give a file path"
                + (" (or - for standard output)" if stdout_ok else ""))
    folder = os.path.dirname(os.path.abspath(text))
    if not os.path.isdir(folder):
        return f"{text}: the folder {folder} does not exist: create it first, or give another path"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{text}: the folder {folder} may not be written by you: give a path you may write (or sudo)"
    return ""


def check_output(path: str | os.PathLike, what: str = "", stdout_ok: bool = False) -> None:
    """ValueError in one line (`what` first, e.g. the option) if `path` breaks the rule."""
    problem = output_problem(path, stdout_ok)
    if problem:
        raise ValueError(f"{what} {problem}" if what else problem)


def write_atomic(path: str | os.PathLike, text: str) -> None:
    """Replace `path` with `text` so that a crash leaves the old file or the new, never half
    of one (or write `text` to standard output for `-`). Refused, as `check_output` says,
    for anything but a regular file or a new one.

    Temp file in the same folder (os.replace is atomic only within a file system),
    fsync before the rename (else the rename can reach the disk before the data),
    fsync of the folder after it (else the rename itself can be lost at a power cut).
    """
    if os.fspath(path) == STDOUT:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    check_output(path)
    path = Path(path)
    # (the temp name cut so that it fits a file name where the file's own name does)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:200]}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:     # the text's own line ends
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes 0600; keep the old file's permissions (never its set-id or sticky
        # bits), else the usual 0644
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        os.replace(tmp, path)
    except BaseException:  # KeyboardInterrupt too: never leave the temp file behind
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class Stream:
    """A file written as it goes (telemetry lines, a recording): `path`, or standard output
    for `-`, which `close` leaves open. `sync` puts what is written onto the disk when it
    is a file (a pipe or a terminal has no disk to wait for); `tell` counts what was
    written, so a writer that asks where it is (MCAP's, for its index) can write to a pipe."""

    def __init__(self, path: str | os.PathLike, binary: bool = False):
        self.path = os.fspath(path)
        if self.path == STDOUT:
            self.file = sys.stdout.buffer if binary else sys.stdout
            self._owned = False
        else:
            self.file = open(self.path, "wb" if binary else "w", encoding=None if binary else "utf-8")
            self._owned = True
        try:
            self._durable = stat.S_ISREG(os.fstat(self.file.fileno()).st_mode)
        except (OSError, ValueError, AttributeError):      # a stand-in stdout (a test's capture)
            self._durable = False
        self._written = 0

    def write(self, data) -> int:
        self.file.write(data)
        self._written += len(data)
        return len(data)

    def tell(self) -> int:
        return self._written

    def flush(self) -> None:
        self.file.flush()

    def sync(self) -> None:
        self.file.flush()
        self.fsync()

    def fsync(self) -> None:
        """What was flushed onto the disk (no flush: safe from another thread than the writer's)."""
        if self._durable:
            os.fsync(self.file.fileno())

    def close(self) -> None:
        if self._owned:
            self.file.close()
        else:
            self.file.flush()
