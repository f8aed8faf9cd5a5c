"""`polypod emulate --board B`: a virtual robot to try the hardware commands on.

The board's servos (the package's Dynamixel emulator, behind a pseudo-terminal) and
its toe-sensor chips (MPR121 or ADS1115 register-level models, behind a Unix socket standing in for the
I2C bus), with a copy of the board pointing at both. Runs until stopped (Ctrl-C,
SIGTERM). `run --hardware`, `doctor`, `calibrate` and `servo` then work against it
from another shell, through the same drivers as on the robot. Under systemd
(polypod-virtual.service, `service install --virtual`) it says READY=1 once the
board copy names the new pseudo-terminal. It writes only its own files in --dir.

With --physics the servos and toes are those of the board's MuJoCo model on the wall
clock (emulators/physics_robot.py): the virtual robot walks on --terrain, its true body
pose of each walk goes to a tracking file, and it is put back at the start after each.
"""
from __future__ import annotations

import gc
import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path

from polypod.cli.common import add_board_options, load, number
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
    p.add_argument("--physics", nargs="*", default=None, metavar="FIELD=VALUE",
                   help="a body and a ground: the board's MuJoCo model moves the servos and loads the toes (the "
                        "'physics' extra); FIELD=VALUE items change its PhysicsParams (sim_hal/physics_params.py)")
    p.add_argument("--terrain", default="flat", metavar="SPEC",
                   help="with --physics: the ground, as `polypod run --terrain` takes it (default flat)")
    p.add_argument("--seed", type=number(0, 2**31, integer=True), default=0,
                   help="with --physics: the terrain's seed until `experiment --prompts auto` asks for its trial's "
                        "(and the toe chips' noise; default 0)")
    p.add_argument("--horn-offsets-deg", type=number(0, 30), default=0.0, metavar="D",
                   help="with --physics: every servo horn seated off its centre by a draw within +-D deg (seeded "
                        "by --seed), as on a robot before `calibrate zero`; the calibration written holds them")
    p.add_argument("--world-set", action="append", default=[], metavar="KEY=VALUE",
                   help="with --physics: a board value of the world's robot only (the firmware keeps the board's): "
                        "a robot unlike its board, e.g. geometry.h_l_m=0.012")
    p.add_argument("--hidden-robot", type=number(0, 2**31, integer=True), default=None, metavar="SEED",
                   help="with --physics: a robot whose physical parameters (the design space's `physics:` ones: "
                        "friction, bands, toe springs) are drawn with this seed, kept from you in "
                        "DIR/hidden_robot.toml: identify it from its experiments (docs/studies.md)")
    p.add_argument("--tracking", default=None, metavar="CSV",
                   help="with --physics: the motion-capture file each walk's true pose is written to "
                        "(default DIR/tracking.csv; `experiment --hardware --tracking CSV` reads it)")
    p.set_defaults(func=emulate)


def emulate(args) -> int:
    from polypod.emulators.robot import EMULATED_LATENCY_MS, EMULATED_RATE_HZ, VirtualRobot
    if args.set:
        raise ValueError("--set does not carry into the emulated board's copy: pass it to the commands you run "
                         "against the emulator")
    board = load(args)
    if args.physics is None:
        given = [o for o, v, default in (("--terrain", args.terrain, "flat"), ("--seed", args.seed, 0),
                                          ("--horn-offsets-deg", args.horn_offsets_deg, 0.0),
                                          ("--world-set", args.world_set, []), ("--tracking", args.tracking, None),
                                          ("--hidden-robot", args.hidden_robot, None))
                 if v != default]
        if given:
            raise ValueError(f"{', '.join(given)}: options of the physics virtual robot; add --physics")
    make = _physics_robot(args, board) if args.physics is not None else None
    directory = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="polypod-emulate-"))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        with (make(directory) if make else VirtualRobot(board, directory)) as robot:
            # Servos answer in bounded time whatever the load; a full collection over the
            # start-up heap took 13-15 ms here. What start-up made is never scanned again.
            gc.freeze()
            chips = ", ".join(f"{c.name} at 0x{c.address:02X}" for c in board.sensors.chips)
            bauds = sorted({b.baud for b in board.buses})
            print(f"polypod emulate: {board.name}, {len(robot.servos)} servos at "
                  f"{', '.join(str(b) for b in bauds)} bps, {board.sensors.driver.upper()} {chips} "
                  f"({'in physics on ' + args.terrain if make else 'the toes follow the lift motors'}; "
                  f"the board copy allows {EMULATED_LATENCY_MS:g} ms a reply and loops at {EMULATED_RATE_HZ:g} Hz)")
            print(f"port:  {robot.port}   (--port for polypod servo and calibrate scan / set-id; on a busy "
                  "machine give scan --timeout-ms 20)")
            print(f"board: {robot.board_path}   (--board for run --hardware, doctor and the other calibrate steps)")
            if make:
                print(f"tracking: {robot.tracking}   (--tracking for experiment --hardware; written after each "
                      f"walk, and the robot is put back at the start)")
                print(f"mocap: {robot.pose_file}   (--mocap for run --hardware: the head's pose, live)")
            print(f"try:   polypod doctor --board {robot.board_path}")
            print("type `up` + Enter to hold the robot off the ground (every toe in the air, as calibrate "
                  "contacts asks), `down` to stand it again")
            print("Ctrl-C stops it" + ("" if args.dir else f"; {directory} is removed then (--dir keeps a folder)"),
                  flush=True)
            threading.Thread(target=_hold_from_stdin, args=(robot,), name="hold", daemon=True).start()
            notifier = Notifier.from_env()
            notifier.ready()
            failed = robot.failed if make else threading.Event()
            while not stop.wait(0.5) and not failed.is_set():
                pass
            notifier.stopping()
            if make:
                print(robot.report(), file=sys.stderr)
                if failed.is_set():
                    print(f"polypod emulate: {robot.failure}", file=sys.stderr)
                    return 3
    finally:
        if not args.dir:
            shutil.rmtree(directory, ignore_errors=True)
    print("polypod emulate: stopped", file=sys.stderr)
    return 0


def _physics_robot(args, board):
    """What builds the physics robot (every option checked before anything starts)."""
    import random
    import math
    from dataclasses import replace
    from polypod.boards import load_board
    from polypod.cli.sim_study import physics_changes
    from polypod.sim.physics_params import DEFAULT
    from polypod.sim.terrain import make_terrain
    changes = dict(physics_changes(args.physics))
    hidden = _hidden_robot(args.hidden_robot) if args.hidden_robot is not None else {}
    params = replace(DEFAULT, **{**hidden, **changes})
    make_terrain(args.terrain, args.seed)               # a bad spec says so now
    if args.tracking:                                   # and so does a tracking file that cannot be one
        from polypod.boards.files import check_output
        check_output(args.tracking, "--tracking")
    load_board(board.path, tuple(args.world_set))       # and so does a bad --world-set
    draw = random.Random(args.seed)
    offsets = {j.name: math.radians(draw.uniform(-args.horn_offsets_deg, args.horn_offsets_deg))
               for j in board.joints}

    def make(directory):
        from polypod.emulators.physics_robot import PhysicsRobot
        if hidden:
            from polypod.boards.files import write_atomic
            Path(directory).mkdir(parents=True, exist_ok=True)
            write_atomic(str(Path(directory) / "hidden_robot.toml"),
                         "# polypod emulate --hidden-robot: the virtual robot's physical parameters (PhysicsParams\n"
                         "# fields), drawn from the design space; compare with what identify recovers\n" +
                         "".join(f"{k} = {v!r}\n" for k, v in sorted(hidden.items())))
        return PhysicsRobot(board, directory, args.seed, args.terrain, params,
                            tuple(args.world_set), offsets, args.tracking)
    return make


def _hidden_robot(seed: int) -> dict[str, float]:
    """The design space's physics parameters drawn uniformly (log-uniformly where its
    scale says so) with `seed`: {PhysicsParams field: value}."""
    import dataclasses
    import random
    from polypod.lab.design_space import from_unit, load_space
    space = load_space()
    physical = dataclasses.replace(space, params=tuple(p for p in space.params if p.kind == "physics"))
    rng = random.Random(seed)
    robot = from_unit(physical, [rng.random() for _ in physical.params])
    return {physical.param(name).target: value for name, value in robot.items()}


def _hold_from_stdin(robot) -> None:
    """`up` / `down` lines lift the virtual robot off the ground and put it down (no
    hands can); ends at end of input (under systemd: at once)."""
    for line in sys.stdin:
        word = line.strip().lower()
        if word in ("up", "down"):
            robot.held = word == "up"
            print(f"robot {'held off the ground' if robot.held else 'standing'}", flush=True)
