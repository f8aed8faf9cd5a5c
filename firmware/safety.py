"""Tracking monitor: a joint whose present angle stays away from its goal too long.

A servo that does not follow (blocked, torque limit after an alarm, broken horn) is
judged here, in the firmware, from what the HAL reports. The present angle is
compared with where a healthy servo would be: the goals written so far (clamped to
the joint's limits as the backend clamps them) followed at the servo's no-load speed.
So a goal that jumps (the lift motor crosses 2 L at each stance boundary, 0.34 s for
120 deg on an AX-12A) is no fault while the servo travels, and a servo that stops
is one. Joints not read on a tick (None) keep their state: an AX-12A read round-robin
is judged each time it is read, on the HAL's clock.
"""
from __future__ import annotations

import math

from polypod.boards.servos import MODELS


class TrackingFault(Exception):
    def __init__(self, joint: str, error_rad: float, for_s: float):
        super().__init__(f"tracking fault: {joint} is {math.degrees(abs(error_rad)):.1f} deg from where its "
                         f"goals would have taken it, for {for_s:.2f} s")
        self.joint = joint


class TrackingMonitor:
    def __init__(self, board):
        self.names = board.joint_names
        self.lo = [j.min_rad for j in board.joints]
        self.hi = [j.max_rad for j in board.joints]
        self.speed_rad_s = [math.radians(MODELS[j.model].speed_deg_s) for j in board.joints]
        self.limit_rad = board.safety.tracking_error_rad
        self.time_s = board.safety.tracking_time_s
        self.reset()

    def reset(self) -> None:
        self.since: list[float | None] = [None] * len(self.names)
        self.expected: list[float] | None = None   # where healthy servos would be now
        self.t_last: float | None = None

    def check(self, now_s: float, goals_rad, present_rad) -> None:
        """Raise TrackingFault when a joint has been off its expected angle longer than allowed."""
        lo, hi, speed, since, limit = self.lo, self.hi, self.speed_rad_s, self.since, self.limit_rad
        exp = self.expected
        if exp is None:   # first look: a healthy servo is where it is
            exp = self.expected = [min(hi[k], max(lo[k], g)) if p is None else p
                                   for k, (g, p) in enumerate(zip(goals_rad, present_rad))]
        dt = 0.0 if self.t_last is None else now_s - self.t_last
        self.t_last = now_s
        for k, p in enumerate(present_rad):   # one pass: this runs every tick
            g = goals_rad[k]
            g = hi[k] if g > hi[k] else lo[k] if g < lo[k] else g
            e, step = exp[k], speed[k] * dt
            e = (g if g - e < step else e + step) if g > e else (g if e - g < step else e - step)
            exp[k] = e
            if p is None:
                continue
            if abs(p - e) <= limit:
                since[k] = None
            elif since[k] is None:
                since[k] = now_s
            elif now_s - since[k] > self.time_s:
                raise TrackingFault(self.names[k], p - e, now_s - since[k])
