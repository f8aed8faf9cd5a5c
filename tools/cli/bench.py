"""`polypod bench`: the performance figures of polypod.lab.bench and its extra benches,
printed board by board. Figures only, no pass or fail."""
from __future__ import annotations

import importlib
import os

from polypod import boards
from polypod.lab.bench import (EXTRA_BENCHES, firmware_tick, gait_plain_vs_numpy, recording_cost, rss_over_hour,
                               sim_speed, startup_s)


def register(sub) -> None:
    p = sub.add_parser("bench", help="print performance figures (tick compute, simulator speed, start-up, memory)",
                       description="Performance figures measured on this machine, side by side in one run: "
                                   "firmware tick compute, the simulators' speed, start-up time, memory over a "
                                   "simulated hour, and the hardware backend over a pty to the servo emulator. "
                                   "Figures only, no pass or fail.")
    p.add_argument("--board", action="append", default=None,
                   help="a board to measure, repeatable (default: both shipped)")
    p.add_argument("--quick", action="store_true",
                   help="a few seconds: skip the simulated-hour memory run and the model, physics, studies, live "
                        "and real-time benches (the hardware bench stays)")
    p.add_argument("--against", metavar="TREE",
                   help="another polypod source tree (e.g. git worktree add /tmp/old <commit>) whose footprint on "
                        "this machine is measured alternately with this one's, in the same run")
    p.set_defaults(func=bench_cmd)


def bench_cmd(args) -> int:
    names = args.board or ["centipede12", "centipede8"]
    if args.against and not os.path.isfile(os.path.join(args.against, "pyproject.toml")):
        raise ValueError(f"--against {args.against}: not a polypod source tree (no pyproject.toml there); give a "
                         "checkout, e.g. git worktree add /tmp/old <commit>")
    for name in names:
        board = boards.load_board(name)
        p50, p99 = firmware_tick(board)
        plain, vec = gait_plain_vs_numpy(board)
        speed = sim_speed(board)
        print(f"[{name}] {board.modules} modules at {board.loop.rate_hz:g} Hz")
        print(f"  firmware tick compute (gait+contact+controller+safety+telemetry): median {p50 * 1e3:.1f} us, "
              f"p99 {p99 * 1e3:.1f} us (target: median <= 50 us)")
        print(f"  gait sample: plain Python {plain:.1f} us, numpy {vec:.1f} us (ratio {vec / plain:.1f}x)")
        print(f"  firmware + kinematic simulator: {speed:.0f} simulated s per wall s (target >= 100)")
        if not args.quick:
            rec = recording_cost(board)
            (c0, c1), (u0, u1) = rec["compute_p99_us"], rec["cpu_per_tick_us"]
            print(f"  run --record (MCAP), without / with: tick compute p99 {c0:.1f} / {c1:.1f} us "
                  f"({100 * (c1 - c0) / c0:+.0f} %; goal <= +20 %), CPU per tick with the writer thread "
                  f"{u0:.0f} / {u1:.0f} us")
            r1, r2, wall = rss_over_hour(board)
            print(f"  simulated hour ({wall:.0f} s wall): RSS {r1:.1f} MiB at 6 min, {r2:.1f} MiB at 60 min")
        for title, target, quick in EXTRA_BENCHES:
            if args.quick and not quick:
                continue
            mod, fn = target.split(":")
            print(f"  {title}:")
            for line in getattr(importlib.import_module(mod), fn)(name):
                print(f"    {line}")
    print(f"polypod run: first tick {startup_s():.2f} s after start (target <= 0.5 s)")
    print("footprint on the robot's computer:")
    from polypod.lab.bench_footprint import run as footprint
    quick = {"rounds": 1, "rates_hz": (50,), "window_s": 3.0} if args.quick else {"rounds": 3}
    for line in footprint(names[0], args.against, **quick):
        print(f"  {line}")
    from polypod.lab.bench_alloc import run as allocations
    for line in allocations(names[0]):
        print(f"  {line}")
    from polypod.lab.bench_floor import run as floors
    for line in floors(names[0]):
        print(f"  {line}")
    return 0
