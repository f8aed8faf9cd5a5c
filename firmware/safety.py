"""Tracking monitor: a joint whose present angle stays away from its goal too long.

A servo that does not follow (blocked, torque limit after an alarm, broken horn) is
judged here, in the firmware, from what the HAL reports. The goal compared is the
one written on the previous tick, clamped to the joint's limits as the backend
clamps it. Joints not read on a tick (None) keep their state: an AX-12A read
round-robin is judged each time it is read, on the HAL's clock.
"""
from __future__ import annotations


class TrackingFault(Exception):
    def __init__(self, joint: str, error_rad: float, for_s: float):
        super().__init__(f"tracking fault: {joint} is {abs(error_rad) * 57.29578:.1f} deg from its goal "
                         f"for {for_s:.2f} s")
        self.joint = joint


class TrackingMonitor:
    def __init__(self, board):
        self.names = board.joint_names
        self.lo = [j.min_rad for j in board.joints]
        self.hi = [j.max_rad for j in board.joints]
        self.limit_rad = board.safety.tracking_error_rad
        self.time_s = board.safety.tracking_time_s
        self.since: list[float | None] = [None] * len(self.names)

    def reset(self) -> None:
        self.since = [None] * len(self.names)

    def check(self, now_s: float, goals_rad, present_rad) -> None:
        """Raise TrackingFault when a joint has been off its goal longer than allowed."""
        lo, hi, since, limit = self.lo, self.hi, self.since, self.limit_rad
        for k, p in enumerate(present_rad):
            if p is None:
                continue
            g = min(hi[k], max(lo[k], goals_rad[k]))
            if abs(p - g) <= limit:
                since[k] = None
            elif since[k] is None:
                since[k] = now_s
            elif now_s - since[k] > self.time_s:
                raise TrackingFault(self.names[k], p - g, now_s - since[k])
