"""The `polypod` command line. Each subcommand lives in its own module exposing
`register(subparsers)`; the handler returns the exit code. Errors a user can fix
print one line (`polypod: error: ...`) and exit 2, never a traceback.

Nothing but `sys` is imported before `main()` runs: the parser, the commands and
the package are built inside its Ctrl-C handler, so an interrupt at any moment of
start-up is `polypod: interrupted` and exit 130, not a traceback. Before that, while
the `polypod` entry point imports this package, `polypod.interrupted_while_starting`
does the same (installed by the package's first lines, for the entry point only)."""
from __future__ import annotations

import sys

COMMANDS = ("polypod.cli.run", "polypod.cli.gait", "polypod.cli.budget", "polypod.cli.bench", "polypod.cli.experiment",
            "polypod.cli.plot", "polypod.cli.model", "polypod.cli.service", "polypod.cli.calibrate", "polypod.cli.doctor",
            "polypod.cli.emulate", "polypod.cli.servo", "polypod.cli.board",
            "polypod.cli.sim_study", "polypod.cli.live", "polypod.cli.mjcf", "polypod.cli.urdf", "polypod.cli.identify",
            "polypod.cli.surrogate", "polypod.cli.record",
            "polypod.cli.completion")
# Every command's exit codes (README, "Exit codes"), here where nothing need be imported
# first; a walk's own two are the firmware's: 0 done (EXIT_OK) and 3 a fault, stopped
# safely (EXIT_FAULT), in firmware/runtime.py.
EXIT_PROBLEM = 1        # a check or a robot step did not succeed (doctor, calibrate, servo)
EXIT_USAGE = 2          # bad input or misconfiguration: one line naming it and the fix
EXIT_INTERRUPTED = 130  # Ctrl-C in a command that is not walking (128 + SIGINT)


def _command_module(name: str) -> str:
    return "polypod.cli." + name.replace("-", "_")


def build_parser(argv: list[str] | None = None):
    """The parser. Given the command line, it registers only the command asked for (when it
    is one): the others, and what they import (numpy, the lab), are not loaded on the way to
    the first tick; `polypod --help` or no command registers them all."""
    import argparse
    import importlib

    class Parser(argparse.ArgumentParser):
        """A refused option is one line naming it and where the ranges are (subcommands inherit this)."""

        def error(self, message):
            self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
    from polypod import __version__
    parser = Parser(prog="polypod", description="Firmware for centipede-like multi-legged robots.")
    parser.add_argument("--version", action="version", version=f"polypod {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    words = [a for a in (argv or []) if not a.startswith("-")]
    wanted = [m for m in COMMANDS if words and m == _command_module(words[0])]
    for name in wanted or COMMANDS:
        importlib.import_module(name).register(sub)
    _describe(sub)
    return parser


def _describe(sub) -> None:
    """A command registered with a help line but no description shows that line in its --help."""
    import argparse
    for choice in sub._choices_actions:
        parser = sub.choices[choice.dest]
        if not parser.description:
            parser.description = choice.help[0].upper() + choice.help[1:] + "."
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                _describe(action)


def fail(message: str) -> int:
    print(f"polypod: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    try:
        _take_over_sigint()
        return _main(argv)
    except KeyboardInterrupt:
        import signal
        # stopping already: a second Ctrl-C must not cut the message short nor interrupt the exit
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # the terminal echoed ^C where the cursor was (after a prompt, say): end that line first
        print("\npolypod: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _take_over_sigint() -> None:
    """From here a Ctrl-C is a KeyboardInterrupt, handled by main(): the `polypod` command's
    start-up handler (polypod.interrupted_while_starting) has done its part."""
    import signal

    from polypod import interrupted_while_starting
    if signal.getsignal(signal.SIGINT) is interrupted_while_starting:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _main(argv: list[str] | None) -> int:
    import os

    from polypod.boards import BoardError
    from polypod.hal.interfaces import HalConfigError
    try:
        args = build_parser(sys.argv[1:] if argv is None else argv).parse_args(argv)
    except SystemExit as e:               # --help (0) or a refused option (2): the code, not an exception
        return e.code if isinstance(e.code, int) else EXIT_USAGE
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
