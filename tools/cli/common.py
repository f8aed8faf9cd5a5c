"""Options shared by several subcommands."""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

from polypod import boards


def argparse_hidden():
    """`help=` for an option kept out of --help (test hooks, expert timeouts)."""
    import argparse
    return argparse.SUPPRESS


# a plain decimal: digits, an optional fraction and exponent; not Python's wider float()
# syntax, which reads "5_0" as 50, " 5 " as 5 and other scripts' digits as numbers
_DECIMAL = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"


def number(lo: float, hi: float, integer: bool = False, lo_open: bool = False):
    """An argparse `type` for a numeric option with a documented range: anything but a plain
    decimal (NaN, infinity, "5_0"), a fraction where a whole number is meant and anything
    outside lo..hi (lo excluded with `lo_open`) are refused at parse time, naming the range."""
    import argparse
    import math
    import re
    span = f"{'more than' if lo_open else 'from'} {lo:g} {'and at most' if lo_open else 'to'} {hi:g}"

    def parse(text: str):
        if not re.fullmatch(_DECIMAL, text):
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; give {span}")
        v = float(text)
        if not math.isfinite(v):                       # "1e999"
            raise argparse.ArgumentTypeError(f"{text} is out of range; give {span}")
        if integer and v != int(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number; give {span}")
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


def board_files(spec: str) -> dict[str, str]:
    """The files a board given by name or path reads, found before it is loaded (so that
    a clash is refused even when the board itself is wrong)."""
    path = boards.resolve(spec)
    return {"board file": str(path), "calibration file": str(boards.calibration_path_for(path))}


def _same_file(a: str, b: str) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)       # hard links, bind mounts
    except OSError:
        return False


def package_folders() -> list[str]:
    """The folders of the installed polypod package (the ones pyproject.toml maps onto it),
    resolved through links."""
    import importlib.util
    folders = []
    for name in ("polypod", "polypod.boards", "polypod.hal", "polypod.sim", "polypod.firmware"):
        spec = importlib.util.find_spec(name)
        folders += [os.path.realpath(p) for p in (spec.submodule_search_locations or [])] if spec else []
    return folders


def _inside(path: str, folder: str) -> bool:
    return os.path.commonpath([os.path.realpath(path), folder]) == folder


APPENDED = ("--results",)     # outputs a rerun extends (it runs only the trials missing), never replaces


def refuse_overwrite(outputs, inputs: dict[str, str | None], folders=(), force: bool = False,
                     not_stdout: dict[str, str] | None = None) -> None:
    """Refused before anything is opened or any work done, one line naming both: an output
    (option -> path, a dict or (option, path) pairs) that breaks the rule for the files
    polypod writes (`boards.files`: a regular file, never through a link, never a device
    or FIFO, in a folder that exists and may be written; `-` is standard output, but for
    the options of `not_stdout`, option -> why), an output inside the installed package (a
    shipped board, the code, its data: writing there changes polypod itself), an output
    that is one of the inputs (what -> path) or another output, all resolved through
    links, two outputs to standard output, and, without `force` (the command's --force),
    a file that is there already (but for the APPENDED options). The paths in `folders`
    are output folders, made if missing: the files written into them are outputs too."""
    from polypod.boards.files import STDOUT, check_output
    not_stdout = not_stdout or {}
    given = [(option, out) for option, out in (outputs.items() if isinstance(outputs, dict) else outputs) if out]
    files = [(option, out) for option, out in given if out != STDOUT]
    package = package_folders()
    for option, out in given:
        if out == STDOUT and (option in not_stdout or option in APPENDED or out in folders):
            raise ValueError(f"{option} -: {not_stdout.get(option, 'this option needs a path')}; give a path")
    to_stdout = [option for option, out in given if out == STDOUT]
    if len(to_stdout) > 1:
        raise ValueError(f"{' and '.join(to_stdout)} are both - (standard output): one would garble the other; "
                         "give one of them a path")
    for option, out in files:
        inside = next((f for f in package if _inside(out, f)), None)
        if inside:
            raise ValueError(f"{option} {out} is inside the installed polypod package ({inside}): writing there "
                             "would change polypod itself; write to a path of your own")
        for what, path in inputs.items():
            if path and _same_file(out, path):
                raise ValueError(f"{option} {out} is the {what} ({path}): it would be overwritten; "
                                 "write to another path")
    for i, (a, path_a) in enumerate(files):
        for b, path_b in files[i + 1:]:
            if _same_file(path_a, path_b):
                raise ValueError(f"{a} {path_a} and {b} {path_b} are the same file: one would overwrite the "
                                 "other; give each its own path")
    for option, out in given:
        if out in folders:
            if os.path.islink(out) or (os.path.exists(out) and not os.path.isdir(out)):
                raise ValueError(f"{option} {out}: give a folder of your own (not a link, not a file)")
        elif not any(os.path.dirname(out) == f and not os.path.exists(f) for f in folders):
            check_output(out, option, stdout_ok=True)     # (in a folder not made yet: nothing there)
    for option, out in files:
        if not force and option not in APPENDED and out not in folders and os.path.lexists(out):
            raise ValueError(f"{option} {out} is there already: give another path, or --force to replace it")


def stdout_taken(*paths) -> bool:
    """Whether an output goes to standard output (`-`): the command's own lines go to stderr then."""
    from polypod.boards.files import STDOUT
    return STDOUT in paths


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


def add_json_option(p, what: str = "") -> None:
    p.add_argument("--json", action="store_true",
                   help="print one JSON object instead of the text" + (f" ({what})" if what else "")
                        + "; its shape: docs/command-line.md")


def print_json(value) -> None:
    """One JSON value on stdout: strict JSON (NaN and infinities as null)."""
    import json

    from polypod.firmware.telemetry import _clean
    print(json.dumps(_clean(value), allow_nan=False, default=str))


def add_log_options(p, quiet_help: str = "only warnings and errors", group=None):
    """-q/--quiet and -v/--verbose (debug lines too), exclusive of each other (and of the
    options already in `group`); `log_level(args)` reads them."""
    g = group or p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", help=quiet_help)
    g.add_argument("-v", "--verbose", action="store_true", help="debug lines too")
    return g


def log_level(args, default: str = "info", quiet: str = "warning") -> str:
    if getattr(args, "quiet", False):
        return quiet
    if getattr(args, "verbose", False):
        return "debug"
    return getattr(args, "log_level", None) or default


def add_force_option(p) -> None:
    p.add_argument("--force", action="store_true", help="replace an output file that is there (else refused)")


def add_study_options(p) -> None:
    """The executor and results options every study command takes."""
    add_force_option(p)
    from polypod.lab.runner import CONNECT_TIMEOUT_S, NO_WORKERS_TIMEOUT_S
    p.add_argument("--workers", type=number(1, 1024, integer=True), default=None, metavar="N",
                   help="processes on this machine, 1..1024 (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the trials on a Dask cluster: the scheduler's address, tcp://HOST:PORT (needs the "
                        f"'cluster' extra); it must answer within {CONNECT_TIMEOUT_S:g} s and have a worker within "
                        f"{NO_WORKERS_TIMEOUT_S:g} s")
    p.add_argument("--results", default=None, metavar="PATH",
                   help="JSON-lines file: every finished trial is appended; a rerun runs only the missing ones")
