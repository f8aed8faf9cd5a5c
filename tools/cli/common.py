"""Options shared by several subcommands."""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from polypod import boards


def number(lo: float, hi: float, integer: bool = False, lo_open: bool = False):
    """An argparse `type` for a numeric option with a documented range: NaN, infinity,
    a fraction where a whole number is meant and anything outside lo..hi (lo excluded
    with `lo_open`) are refused at parse time, naming the range."""
    import argparse
    import math
    span = f"{'more than' if lo_open else 'from'} {lo:g} {'and at most' if lo_open else 'to'} {hi:g}"

    def parse(text: str):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; give {span}") from None
        if not math.isfinite(v) or (integer and v != int(v)):
            raise argparse.ArgumentTypeError(f"{text!r} is not {'a whole number' if integer else 'a finite number'}"
                                             f"; give {span}")
        if v < lo or v > hi or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"{text} is out of range; give {span}")
        return int(v) if integer else v
    parse.__name__ = "whole number" if integer else "number"
    return parse


def add_board_options(p, default: str | None = "centipede12") -> None:
    p.add_argument("--board", default=default, required=default is None,
                   help="board name (" + ", ".join(boards.board_names()) + ") or path to a .toml file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a board value, e.g. --set gait.period_s=3 (validated like the file)")


def load(args) -> boards.Board:
    return boards.load_board(args.board, args.set)


def board_inputs(board) -> dict[str, str]:
    """The files a board reads: the board file and its calibration file (which need not
    exist yet: an output there would become one)."""
    return {"board file": str(board.path),
            "calibration file": str(board.calibration_path or boards.calibration_path_for(Path(board.path)))}


def _same_file(a: str, b: str) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)       # hard links, bind mounts
    except OSError:
        return False


def refuse_overwrite(outputs: dict[str, str | None], inputs: dict[str, str | None]) -> None:
    """An output (option -> path) that is one of the inputs (what -> path), resolved
    through links, is refused before anything is opened: one line naming both."""
    for option, out in outputs.items():
        for what, path in inputs.items():
            if out and path and _same_file(out, path):
                raise ValueError(f"{option} {out} is the {what} ({path}): it would be overwritten; "
                                 "write to another path")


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
