"""`polypod emulate --board B`: a virtual robot to try the hardware commands on.

The board's servos (the package's Dynamixel emulator, behind a pseudo-terminal) and
its toe-sensor chips (MPR121 or ADS1115 register-level models, behind a Unix socket standing in for the
I2C bus), with a copy of the board pointing at both. Runs until stopped (Ctrl-C,
SIGTERM). `run --hardware`, `doctor`, `calibrate` and `servo` then work against it
from another shell, through the same drivers as on the robot. Under systemd
(polypod-virtual.service, `service install --virtual`) it says READY=1 once the
board copy names the new pseudo-terminal. It writes only its own files in --dir.
"""
from __future__ import annotations

import gc
import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path

from polypod.cli.common import add_board_options, load
from polypod.cli.sdnotify import Notifier


def register(sub) -> None:
    p = sub.add_parser("emulate", help="a virtual robot (emulated servos and toe sensors) to try commands on",
                       description="Start the board's servos and toe-sensor chips as emulators behind a pseudo-terminal "
                                   "and an I2C stand-in, print the option to pass to the other commands, and run "
                                   "until stopped (Ctrl-C).")
    add_board_options(p)
    p.add_argument("--dir", default=None, metavar="DIR",
                   help="folder for the emulated board file, its calibration and the I2C socket; kept after the "
                        "stop (default: a temporary folder, removed at the stop)")
    p.set_defaults(func=emulate)


def emulate(args) -> int:
    from polypod.emulators.robot import EMULATED_LATENCY_MS, EMULATED_RATE_HZ, VirtualRobot
    if args.set:
        raise ValueError("--set does not carry into the emulated board's copy: pass it to the commands you run "
                         "against the emulator")
    board = load(args)
    directory = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="polypod-emulate-"))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with VirtualRobot(board, directory) as robot:
            # Servos answer in bounded time whatever the load; a full collection over the
            # start-up heap took 13-15 ms here. What start-up made is never scanned again.
            gc.freeze()
            chips = ", ".join(f"{c.name} at 0x{c.address:02X}" for c in board.sensors.chips)
            bauds = sorted({b.baud for b in board.buses})
            print(f"polypod emulate: {board.name}, {len(robot.servos)} servos at "
                  f"{', '.join(str(b) for b in bauds)} bps, {board.sensors.driver.upper()} {chips} (the toes follow the lift motors; "
                  f"the board copy allows {EMULATED_LATENCY_MS:g} ms a reply and loops at {EMULATED_RATE_HZ:g} Hz)")
            print(f"port:  {robot.port}   (--port for polypod servo and calibrate scan / set-id; on a busy "
                  "machine give scan --timeout-ms 20)")
            print(f"board: {robot.board_path}   (--board for run --hardware, doctor and the other calibrate steps)")
            print(f"try:   polypod doctor --board {robot.board_path}")
            print("type `up` + Enter to hold the robot off the ground (every toe in the air, as calibrate "
                  "contacts asks), `down` to stand it again")
            print("Ctrl-C stops it" + ("" if args.dir else f"; {directory} is removed then (--dir keeps a folder)"),
                  flush=True)
            threading.Thread(target=_hold_from_stdin, args=(robot,), name="hold", daemon=True).start()
            notifier = Notifier.from_env()
            notifier.ready()
            while not stop.wait(0.5):
                pass
            notifier.stopping()
    finally:
        if not args.dir:
            shutil.rmtree(directory, ignore_errors=True)
    print("polypod emulate: stopped", file=sys.stderr)
    return 0


def _hold_from_stdin(robot) -> None:
    """`up` / `down` lines lift the virtual robot off the ground and put it down (no
    hands can); ends at end of input (under systemd: at once)."""
    for line in sys.stdin:
        word = line.strip().lower()
        if word in ("up", "down"):
            robot.held = word == "up"
            print(f"robot {'held off the ground' if robot.held else 'standing'}", flush=True)
