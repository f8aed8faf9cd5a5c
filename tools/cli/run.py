"""`polypod run`: walk the robot. The simulator unless --hardware is given: moving
real motors is always explicit."""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time

from polypod.cli.common import (add_board_options, add_force_option, add_log_options, board_inputs, load, log_level,
                                number, refuse_overwrite, setup_logging, stdout_taken)

DEFAULT_TERRAIN = "rugose:0.32"
MAX_CYCLES = 10_000     # a bounded run keeps every cycle record in memory; longer: 0 (until stopped)


def register(sub) -> None:
    p = sub.add_parser("run", help="walk the robot (simulated by default)",
                       description="Walk the robot: by default the 12-legged board in the kinematic simulator on "
                                   "R_g = 0.32 terrain with contact-ratio feedback, 7 cycles.")
    add_board_options(p)
    p.add_argument("--hardware", action="store_true", help="drive the real servos and sensors of the board")
    p.add_argument("--sim", choices=("kinematic", "physics"), default="kinematic", help="which simulator (default kinematic)")
    p.add_argument("--terrain", default=None,
                   help="flat | rugose:RG | composite:RG1@CM,RG2@CM,...,RGk | file:PATH (default rugose:0.32)")
    p.add_argument("--terrain-file", default=None, metavar="CSV", help="a measured height grid (same as --terrain file:CSV)")
    p.add_argument("--controller", default=None, help="feedback | open:DEG | model | seek (default: the board's mode)")
    p.add_argument("--cycles", type=number(0, MAX_CYCLES, integer=True), default=7,
                   help=f"gait cycles to walk, a whole number 0..{MAX_CYCLES}; 0 = until stopped (default 7)")
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0,
                   help="terrain and sensor-noise seed (simulators), 0..4294967295")
    p.add_argument("--telemetry", default=None, metavar="PATH",
                   help="write JSON-lines telemetry here (- for standard output; the run's lines go to stderr)")
    p.add_argument("--record", default=None, metavar="FILE.mcap",
                   help="also record every tick (goals, present angles, contacts, A_v, lateness), every cycle "
                        "and the log into an MCAP file that Foxglove and PlotJuggler open (the foxglove extra; "
                        "- for standard output)")
    p.add_argument("--realtime", action="store_true", help="pace the simulator to the wall clock")
    p.add_argument("--mocap", default=None, metavar="FILE",
                   help="with --hardware: a motion-capture feed, a file your tracker keeps replacing with the head's "
                        "latest pose (one line: unix_time_s x_m y_m z_m qw qx qy qz; `polypod emulate --physics` "
                        "writes DIR/pose): each cycle's displacement, and world -> head in --record and live")
    p.add_argument("--stall", choices=("stop", "count"), default="stop",
                   help="a joint jammed off its path: stop safely (default, always on hardware) or, in a "
                        "simulator, count it and walk on as the experiments do")
    p.add_argument("--video", default=None, metavar="FILE",
                   help="simulators: render the walk to a video (e.g. walk.mp4)")
    p.add_argument("--snapshot", default=None, metavar="PNG",
                   help="simulators: one frame, at the end of the last cycle (- for standard output)")
    p.add_argument("--video-fps", type=number(1, 240), default=30.0,
                   help="frames per simulated second, 1..240 (default 30)")
    p.add_argument("--video-size", default="640x360", help="WIDTHxHEIGHT in pixels, even (default 640x360)")
    p.add_argument("--live-socket", default=None, metavar="PATH",
                   help="Unix socket the live state is served on, for `polypod live` (default: the service's "
                        "/run/polypod/live.sock under systemd, else $XDG_RUNTIME_DIR/polypod/live.sock or "
                        "/tmp/polypod-UID/live.sock; off = none)")
    p.add_argument("--json", action="store_true", help="print one JSON object (cycles, summary) instead of lines")
    add_force_option(p)
    levels = p.add_mutually_exclusive_group()
    levels.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"),
                        help="least severe log line printed (default info: one line a cycle)")
    add_log_options(p, "only warnings and errors (no cycle lines): --log-level warning", group=levels)
    p.set_defaults(func=run)


def terrain_spec(args) -> str | None:
    if args.hardware:
        return None
    return f"file:{args.terrain_file}" if args.terrain_file else (args.terrain or DEFAULT_TERRAIN)


def build(args, board):
    """The HAL the options ask for."""
    from polypod.backends import build_hal
    if args.hardware:
        return build_hal(board, "hardware", mocap=args.mocap)        # which checks the bus budget first
    from polypod.sim.terrain import make_terrain
    return build_hal(board, args.sim, terrain=make_terrain(terrain_spec(args), seed=args.seed), seed=args.seed,
                     realtime=args.realtime)


def _notifier():
    if not os.environ.get("NOTIFY_SOCKET"):
        return None
    from polypod.cli.sdnotify import Notifier
    return Notifier.from_env()


MAX_SOCKET_PATH_BYTES = 107     # sun_path: 108 bytes with its terminating zero (unix(7))


def check_live_socket(args) -> None:
    """--live-socket refused at start, one line: longer than a Unix socket path can be, one
    of the run's files, or inside the installed package."""
    path = args.live_socket
    if not path or path == "off":
        return
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        raise ValueError(f"--live-socket {path[:60]}...: {len(os.fsencode(path))} bytes, longer than a Unix socket's "
                         f"path can be ({MAX_SOCKET_PATH_BYTES}): give a shorter path")
    from polypod.cli.common import _inside, _same_file, package_folders
    for option, other in (("--telemetry", args.telemetry), ("--record", args.record), ("--video", args.video),
                          ("--snapshot", args.snapshot)):
        if other and (_same_file(path, other) or os.path.abspath(path) == os.path.abspath(other)):
            raise ValueError(f"--live-socket {path} is the {option} file: give each its own path")
    inside = next((f for f in package_folders() if _inside(path, f)), None)
    if inside:
        raise ValueError(f"--live-socket {path} is inside the installed polypod package ({inside}): give a path "
                         "of your own")


def _publisher(path: str | None, log):
    """The live state's socket; one warning and none when it cannot open: the robot walks."""
    from polypod.firmware.publish import Publisher, PublishError, default_socket_path
    if path == "off":
        return None
    try:
        return Publisher(path or default_socket_path(), log=log)
    except PublishError as e:
        log.warning("%s; walking without live state", e)
        return None


def _realtime(args, board):
    """SCHED_FIFO, locked memory and CPU affinity for a loop on the wall clock (the robot,
    --realtime); a loop on the virtual clock asks for none. Entered before any thread
    starts (the recorder's writer), so that locking meets it with its small stack."""
    if not (args.hardware or args.realtime):
        return None
    from polypod.firmware.realtime import enter
    return enter(board.loop.realtime_priority, board.loop.cpu_affinity)


def run(args) -> int:
    from polypod import video
    from polypod.firmware.controllers import make_controller
    from polypod.firmware.runtime import EXIT_FAULT, Firmware, Hooks
    from polypod.firmware.telemetry import Telemetry

    board = load(args)
    if args.hardware and (args.terrain or args.terrain_file or args.realtime or args.sim != "kinematic"
                          or args.stall != "stop"):
        raise ValueError("--terrain, --terrain-file, --sim, --realtime and --stall are simulator options; drop them "
                         "with --hardware (on the robot a jammed joint always stops it: the servos need it)")
    if args.mocap and not args.hardware:
        raise ValueError("--mocap is the robot's motion capture: a simulator knows where its robot is; add "
                         "--hardware or drop it")
    check_record(args)
    spec = terrain_spec(args) or ""
    refuse_overwrite({"--telemetry": args.telemetry, "--record": args.record, "--video": args.video,
                      "--snapshot": args.snapshot, "--json": "-" if args.json else None},
                     {**board_inputs(board), "terrain file": spec[5:] if spec.startswith("file:") else None},
                     force=args.force, not_stdout={"--video": "a video file is written with seeks, which a pipe "
                                                              "cannot take"})
    lines_out = sys.stderr if args.json or stdout_taken(args.telemetry, args.record, args.snapshot) else sys.stdout
    check_live_socket(args)
    log = setup_logging(log_level(args), cycles_to_stderr=lines_out is sys.stderr)
    controller = make_controller(board, args.controller)
    video.prepare(args)
    hal = build(args, board)
    realtime = _realtime(args, board)
    info = {"backend": "hardware" if args.hardware else args.sim, "terrain": terrain_spec(args),
            "seed": None if args.hardware else args.seed, "argv": sys.argv[1:]}
    recording = None
    if args.record:
        from polypod.record import Recorder
        recording = Recorder(args.record, board, on_wall_clock=args.hardware or args.realtime)
    publisher = _publisher(args.live_socket, log)
    recorder, telemetry = video.start(args, hal, Telemetry(args.telemetry, publisher),
                                      math.degrees(controller.initial_rad()))
    if recording is not None:
        telemetry = recording.attach(telemetry, log)
    hint = "" if args.hardware else ("in a simulator a joint can jam on a block face: --stall count walks on, "
                                     "as the experiments do")
    fw = Firmware(board, hal, controller, telemetry, _notifier(), log, run_info=info,
                  hooks=Hooks(stop_on_tracking=args.stall == "stop", tracking_hint=hint, recorder=recording))
    log.info("%s", first_line(args, board, controller))
    if realtime is not None:
        for line in realtime.warnings:
            log.warning("%s", line)
        log.info("%s", realtime.line())
        info["realtime"] = realtime.as_record()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: fw.request_stop(signal.Signals(signum).name))
    t_start = time.time()
    try:
        result = fw.run(args.cycles or None)
    finally:
        written = recorder.close() if recorder is not None else []   # a video ends where the run did
        if publisher is not None:
            publisher.close()
        record_error = recording.close() if recording is not None else None
    if record_error:                      # the file could not be finished after the walk: a fault too
        log.error("%s", record_error)
        result.exit_code = result.exit_code or EXIT_FAULT
    for path in written:
        log.info("wrote %s", path)
    if args.telemetry:
        n = result.summary["cycles"]
        print(f"telemetry: {n} cycle record{'s' if n != 1 else ''} and the summary written to "
              f"{_where(args.telemetry)}", file=lines_out)
    if recording is not None and not record_error and not recording.error:
        print(f"recording: {recording.ticks} ticks and {result.summary['cycles']} cycle records written to "
              f"{_where(args.record)}", file=lines_out)
    if args.json:
        cycles = [{k: c[k] for k in ("cycle", "gamma", "a_v_deg", "a_v_next_deg", "displacement_bl", "per_leg",
                                     "faulty_legs")} for c in result.cycles]
        print(json.dumps({"board": board.name, "controller": controller.name, **info,
                          "started_unix_s": t_start, "cycles": cycles, "summary": result.summary}))
    else:
        print(summary_line(result.summary, board, args), file=lines_out)
    return result.exit_code


def _where(path: str) -> str:
    return "standard output" if path == "-" else os.path.abspath(path)


def check_record(args) -> None:
    """One way to each file: --telemetry is JSON lines (what plot, identify and the experiments
    read), --record is MCAP (what Foxglove and PlotJuggler read)."""
    if args.telemetry and args.telemetry.lower().endswith(".mcap"):
        raise ValueError(f"--telemetry {args.telemetry}: the telemetry is JSON lines (polypod plot reads it); "
                         "for an MCAP file give --record FILE.mcap (with or without --telemetry)")
    if args.record and args.record != "-" and not args.record.lower().endswith(".mcap"):
        raise ValueError(f"--record {args.record}: give a file ending in .mcap (Foxglove and PlotJuggler open "
                         "MCAP by its extension)")
    if args.record:
        from polypod.record import require
        require()


def first_line(args, board, controller) -> str:
    """What this run is: board, backend, terrain (saying when it is the default), controller, length."""
    length = "until stopped" if not args.cycles else f"{args.cycles:g} cycle{'s' if args.cycles != 1 else ''}"
    if args.hardware:
        where = "on the hardware (" + ", ".join(f"bus {b.name} on {b.device}" for b in board.buses) \
                + f", I2C {board.sensors.i2c_bus})"
    else:
        terrain = terrain_spec(args)
        default = " (the default; --terrain flat|rugose:RG|... to change)" if terrain == DEFAULT_TERRAIN else ""
        where = f"in the {args.sim} simulator on {terrain}{default}, seed {args.seed}"
    return f"run: {board.name} {where}, controller {controller.name}, {length}"


def summary_line(s: dict, board, args) -> str:
    cycles = f"{s['cycles']} cycle{'s' if s['cycles'] != 1 else ''}"
    if s["speed_blc_mean"] is None:
        speed = "n/a" + (" (hardware)" if args.hardware else "")
    else:
        m_s = s["speed_blc_mean"] * board.body_length_m / board.gait.period_s
        speed = (f"{s['speed_blc_mean']:.3f} BLC = {m_s:.4f} m/s "
                 f"({s['speed_blc_mean'] * board.body_length_m:.3f} m a {board.gait.period_s:g} s cycle)")
    gamma = "n/a" if s["gamma_mean"] is None else f"{s['gamma_mean']:.3f}"
    stalls = f", stalls {s['stalls']}" if args.stall == "count" else ""
    return (f"summary: {cycles}, mean speed {speed}, mean gamma {gamma}, overruns {s['overruns']}{stalls}, "
            f"stop: {s['stop_reason']}")
