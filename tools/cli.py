"""The `polypod` command line. Each subcommand lives in its own module exposing
`register(subparsers)`; the handler returns the exit code. Errors a user can fix
print one line (`polypod: error: ...`) and exit 2, never a traceback."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from boards import BoardError
from hal.interfaces import HalConfigError

COMMANDS = ("tools.run_cmd", "tools.gait_cmd", "tools.budget_cmd", "tools.bench_cmd", "tools.experiment_cmd",
            "tools.plot_cmd", "tools.model_cmd", "tools.service_cmd", "tools.calibrate_cmd", "tools.doctor_cmd",
            "tools.sim_study_cmd")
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
        return 130


if __name__ == "__main__":
    sys.exit(main())
