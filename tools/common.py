"""Options shared by several subcommands."""
from __future__ import annotations

import logging
import sys

import boards


def add_board_options(p, default: str | None = "centipede12") -> None:
    p.add_argument("--board", default=default, required=default is None,
                   help="board name (" + ", ".join(boards.board_names()) + ") or path to a .toml file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a board value, e.g. --set gait.period_s=3 (validated like the file)")


def load(args) -> boards.Board:
    return boards.load_board(args.board, args.set)


def setup_logging(level: str = "info", cycles_to_stderr: bool = False) -> logging.Logger:
    """polypod's log: per-cycle and info lines to stdout (stderr with --json), warnings and errors to stderr."""
    log = logging.getLogger("polypod")
    log.handlers.clear()
    log.propagate = False
    log.setLevel(getattr(logging, level.upper()))
    out = logging.StreamHandler(sys.stderr if cycles_to_stderr else sys.stdout)
    out.addFilter(lambda r: r.levelno < logging.WARNING)
    out.setFormatter(logging.Formatter("%(message)s"))
    err = logging.StreamHandler(sys.stderr)
    err.setLevel(logging.WARNING)
    err.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    log.addHandler(out)
    log.addHandler(err)
    return log
