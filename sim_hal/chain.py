"""Where the vertical wave puts each leg pivot: the chain's own shape, without any ground.

Model 2 reads theta_v of joint i as a local pitch of module i about a front neighbour
held at the stance height, so a joint bent down lowers that module's leg pivot by
d_l sin(theta_v) and the reach grows to h_r = d_l sin(theta_v) + h_l cos(theta_v).
But the joints are relative: module i's pitch is the sum of theta_v over joints 1..i,
and every joint bent down is also a crest of the body's shape (the chain bends down on
both sides of it). `pivot_offsets_m` gives that shape for a rigid chain: each pivot's
height, and each module's pitch, about the straight line the chain best rests on (a
least-squares fit: the chain placed on average ground, which the kinematic simulator
then sets on its footholds). `polypod.lab.contact_cases.lowering_m` measures with it what
the wave does to the module it "lowers": Model 2 says d_l sin(theta); the chain gives
less, nothing, or the opposite. Pure Python: the kinematic simulator calls it every tick.
"""
from __future__ import annotations

import math


def pivot_offsets_m(segment_m: float, d_l_m: float, theta_rad) -> tuple[list[float], list[float]]:
    """(pivot heights, module pitches) of a rigid chain with relative pitch angles theta
    (joint i at the front of module i; positive swings module i's rear down;
    CONVENTIONS.md), both about the chain's least-squares line: heights in metres (up),
    pitches in radians (rear down). The head in front of joint 1 is level."""
    sin = math.sin
    pitch, z, pivots = [], 0.0, []
    a = 0.0
    for th in theta_rad:
        a += th
        pitch.append(a)
        pivots.append(z - d_l_m * sin(a))
        z -= segment_m * sin(a)
    n = len(pivots)
    if n < 2:
        return [0.0] * n, [0.0] * n
    mean_i, mean_z = (n - 1) / 2.0, sum(pivots) / n
    slope = sum((i - mean_i) * (p - mean_z) for i, p in enumerate(pivots)) / (n * (n * n - 1) / 12.0)
    line_pitch = math.atan2(-slope, segment_m)          # the line falls `slope` a module: its rear-down pitch
    return ([p - mean_z - slope * (i - mean_i) for i, p in enumerate(pivots)],
            [a - line_pitch for a in pitch])
