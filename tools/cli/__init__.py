"""The `polypod` command line. Each subcommand lives in its own module exposing
`register(subparsers)`; the handler returns the exit code. Errors a user can fix
print one line (`polypod: error: ...`) and exit 2, never a traceback."""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from polypod.boards import BoardError
from polypod.hal.interfaces import HalConfigError

COMMANDS = ("polypod.cli.run", "polypod.cli.gait", "polypod.cli.budget", "polypod.lab.bench", "polypod.lab.experiments",
            "polypod.cli.plot", "polypod.cli.model", "polypod.cli.service", "polypod.cli.calibrate", "polypod.cli.doctor",
            "polypod.lab.sim_study", "polypod.cli.live", "polypod.cli.mjcf", "polypod.cli.identify")
EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="polypod", description="Firmware for centipede-like multi-legged robots.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def fail(message: str) -> int:
    print(f"polypod: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:
        # the reader (e.g. `| head`) closed early: not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (BoardError, ValueError, OSError, HalConfigError) as e:
        # ValueError covers TerrainError and controller specs; OSError a file the user named;
        # HalConfigError a device that is missing, not ours to open, or not what the board says
        return fail(str(e))
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # stopping already: a second Ctrl-C must not interrupt the exit
        return 130

