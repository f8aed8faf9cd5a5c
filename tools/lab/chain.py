"""Where the vertical wave puts each leg pivot: the chain's own shape, without any ground.

Model 2 reads theta_v of joint i as a local pitch of module i about a front neighbour
held at the stance height, so a joint bent down lowers that module's leg pivot by
d_l sin(theta_v) and the reach grows to h_r = d_l sin(theta_v) + h_l cos(theta_v).
But the joints are relative: module i's pitch is the sum of theta_v over joints 1..i,
and every joint bent down is also a crest of the body's shape (the chain bends down on
both sides of it). This module computes that shape for a board's chain, rigid, and
measures each pivot's height about the straight line the chain best rests on (a
least-squares fit: the whole chain placed on average ground). The slope of that height
on the joint's own angle says what the wave does to a module it "lowers": Model 2 says
-d_l (a pivot d_l sin(theta) lower); the chain can give less, nothing, or the opposite.
Small angles are not assumed; the slope is averaged over a cycle of the wave.
"""
from __future__ import annotations

import math

import numpy as np


def pivot_heights_m(modules: int, segment_m: float, d_l_m: float, theta_rad: np.ndarray) -> np.ndarray:
    """Leg pivot heights of a rigid chain with relative pitch angles theta (joint i at the
    front of module i; positive swings module i's rear down; CONVENTIONS.md), about the
    chain's least-squares line. The head in front of joint 1 is level."""
    pitch = np.cumsum(theta_rad)                                   # each module's own pitch, rear down
    joint_z = np.concatenate(([0.0], -segment_m * np.cumsum(np.sin(pitch[:-1]))))
    pivot = joint_z - d_l_m * np.sin(pitch)
    i = np.arange(modules)
    return pivot - np.polyval(np.polyfit(i, pivot, 1), i)


def wave_angles_rad(modules: int, xi: float, a_v_rad: float, tau_b_rad: float, vertical_phase_rad: float = 0.0):
    """theta_v of every joint at body phase tau_b (the gait's vertical wave, firmware/gait.py)."""
    lag = 2.0 * math.pi * xi * np.arange(modules) / modules
    return a_v_rad * np.cos(2.0 * (tau_b_rad - lag) + vertical_phase_rad)


def lowering_m(board, a_v_rad: float, phases: int = 48) -> float:
    """How far a joint bent down by a_v lowers its own module's pivot (negative: raises it),
    over a cycle of the wave: the slope of pivot height on theta_v, times -a_v. Model 2's
    value is d_l sin(a_v)."""
    n, g = board.modules, board.geometry
    num = den = 0.0
    for tau in np.linspace(0.0, 2.0 * math.pi, phases, endpoint=False):
        theta = wave_angles_rad(n, board.gait.xi, a_v_rad, tau)
        z = pivot_heights_m(n, g.segment_length_m, g.d_l_m, theta)
        num += float(theta @ z)
        den += float(theta @ theta)
    return -num / den * a_v_rad if den else 0.0
