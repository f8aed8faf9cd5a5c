"""`polypod gait`: one cycle of joint targets as CSV, in the conventions of firmware/CONVENTIONS.md."""
from __future__ import annotations

import csv
import math
import sys

from polypod.cli.common import add_board_options, load, number


def register(sub) -> None:
    p = sub.add_parser("gait", help="print one gait cycle of targets as CSV",
                       description="One gait cycle of joint targets and the ideal stance as CSV, one row a loop "
                                   "tick: t_s, then per module body yaw, body pitch, both leg yaws and the lift in "
                                   "degrees, the lift side and both legs' stance (conventions: "
                                   "firmware/CONVENTIONS.md).")
    add_board_options(p)
    p.add_argument("--a-v-deg", type=number(0, 50), default=None,
                   help="vertical amplitude, 0..50 deg (default: the board's start A_v)")
    p.add_argument("--rate-hz", type=number(1, 1000), default=None,
                   help="sample rate, 1..1000 Hz (default: the board's loop rate)")
    p.set_defaults(func=gait)


def header(n: int) -> list[str]:
    cols = ["t_s"]
    for i in range(1, n + 1):
        cols += [f"body_yaw_deg_{i}", f"body_pitch_deg_{i}", f"leg_yaw_left_deg_{i}", f"leg_yaw_right_deg_{i}",
                 f"leg_lift_deg_{i}", f"lift_side_{i}", f"stance_left_{i}", f"stance_right_{i}"]
    return cols


def gait(args) -> int:
    from polypod.firmware.gait import Gait
    board = load(args)
    rate = args.rate_hz or board.loop.rate_hz
    if rate <= 0:
        raise ValueError("--rate-hz must be > 0")
    a_v_deg = math.degrees(board.controller.a_v_start_rad) if args.a_v_deg is None else args.a_v_deg
    if not 0 <= a_v_deg <= math.degrees(board.controller.a_v_max_rad) + 1e-9:
        raise ValueError(f"--a-v-deg must be within 0..{math.degrees(board.controller.a_v_max_rad):g} (board limit)")
    g, n = Gait(board), board.modules
    w = csv.writer(sys.stdout, lineterminator="\n")
    w.writerow(header(n))
    steps = round(board.gait.period_s * rate)
    for k in range(steps):
        t = k / rate
        q, stance = g.targets(t, math.radians(a_v_deg))
        row = [f"{t:.4f}"]
        for i in range(n):
            yaw, pitch, leg, lift = (math.degrees(v) for v in q[4 * i:4 * i + 4])
            side = 1 if lift > 0 else -1 if lift < 0 else 0
            right = math.degrees(g.right_leg_angle(t, i + 1))
            row += [f"{yaw:.4f}", f"{pitch:.4f}", f"{leg:.4f}", f"{right:.4f}", f"{lift:.4f}", side,
                    int(stance[i]), int(stance[n + i])]
        w.writerow(row)
    return 0
