"""Options shared by several subcommands."""
from __future__ import annotations

import logging
import os
import sys
import tempfile
from pathlib import Path

from polypod import boards


def add_board_options(p, default: str | None = "centipede12") -> None:
    p.add_argument("--board", default=default, required=default is None,
                   help="board name (" + ", ".join(boards.board_names()) + ") or path to a .toml file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a board value, e.g. --set gait.period_s=3 (validated like the file)")


def load(args) -> boards.Board:
    return boards.load_board(args.board, args.set)


class _CurrentStream(logging.StreamHandler):
    """Writes to whatever sys.stdout / sys.stderr is at the time of the record, so a
    second in-process `main()` (tests, pytest's capture) never writes to a closed stream."""

    def __init__(self, name: str):
        super().__init__()
        self.name_of_stream = name

    def emit(self, record):
        self.stream = getattr(sys, self.name_of_stream)
        super().emit(record)


def setup_logging(level: str = "info", cycles_to_stderr: bool = False) -> logging.Logger:
    """polypod's log: per-cycle and info lines to stdout (stderr with --json), warnings and errors to stderr."""
    log = logging.getLogger("polypod")
    log.handlers.clear()
    log.propagate = False
    log.setLevel(getattr(logging, level.upper()))
    out = _CurrentStream("stderr" if cycles_to_stderr else "stdout")
    out.addFilter(lambda r: r.levelno < logging.WARNING)
    out.setFormatter(logging.Formatter("%(message)s"))
    err = _CurrentStream("stderr")
    err.setLevel(logging.WARNING)
    err.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    log.addHandler(out)
    log.addHandler(err)
    return log


def write_atomic(path: str | os.PathLike, text: str) -> None:
    """Replace `path` with `text` so that a crash leaves the old file or the new, never half of one.

    Temp file in the same folder (os.replace is atomic only within a file system),
    fsync before the rename (else the rename can reach the disk before the data),
    fsync of the folder after it (else the rename itself can be lost at a power cut).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes 0600; keep the old file's mode, else the usual 0644
        os.chmod(tmp, path.stat().st_mode & 0o7777 if path.exists() else 0o644)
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
