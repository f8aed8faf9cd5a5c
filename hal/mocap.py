"""A motion-capture feed: the body's pose in the world, from a file a tracker keeps
replacing (`polypod run --hardware --mocap FILE`; `polypod emulate --physics` writes
one for the virtual robot).

The file holds one line, `unix_time_s x_m y_m z_m qw qx qy qz`: the head's position
(metres, the world frame: x along the walk's start heading, z up) and orientation (a
unit quaternion) at that time. A tracker writes it whole and renames it into place
(a reader never sees half a line). The feed reads it at most every READ_PERIOD_S and
gives no pose when the newest one is older than STALE_S, the file is missing or its
line does not parse: a robot walks on without its motion capture, and says so once.
"""
from __future__ import annotations

import math
import time

READ_PERIOD_S = 0.02        # the loop asks every tick; the file is read at 50 Hz at most
STALE_S = 0.5               # an older pose is no pose: the tracker stopped or lost the robot
MAX_BYTES = 512


def parse_pose(line: str) -> tuple[float, tuple[float, ...]] | None:
    """(unix time, (x, y, z, qw, qx, qy, qz)) of a feed line, or None if it is not one."""
    parts = line.split()
    if len(parts) != 8:
        return None
    try:
        values = [float(p) for p in parts]
    except ValueError:
        return None
    if not all(math.isfinite(v) for v in values):
        return None
    norm = math.sqrt(sum(v * v for v in values[4:]))
    if not 0.9 < norm < 1.1:
        return None
    return values[0], tuple(values[1:4]) + tuple(v / norm for v in values[4:])


class PoseFeed:
    """`pose()`: the newest fresh pose (x, y, z, qw, qx, qy, qz), or None. `said(text)`
    is called once when the feed first gives no pose, and once when it comes back."""

    def __init__(self, path: str, said=lambda text: None, wall=time.time, clock=time.monotonic):
        self.path, self._said, self._wall, self._clock = path, said, wall, clock
        self._read_at = -math.inf
        self._pose: tuple[float, tuple[float, ...]] | None = None
        self._lost: bool | None = None

    def pose(self) -> tuple[float, ...] | None:
        now = self._clock()
        if now - self._read_at >= READ_PERIOD_S:
            self._read_at = now
            self._pose = self._read()
        lost = self._pose is None or self._wall() - self._pose[0] > STALE_S
        if lost and self._lost is not True:
            self._said(f"motion capture: no fresh pose in {self.path} (missing, older than {STALE_S:g} s or "
                       "not `unix_time_s x_m y_m z_m qw qx qy qz`): walking on without it")
        elif not lost and self._lost:
            self._said(f"motion capture: poses from {self.path} again")
        self._lost = lost
        return None if lost else self._pose[1]

    def _read(self):
        try:
            with open(self.path, "rb") as f:
                text = f.read(MAX_BYTES)
        except OSError:
            return None
        try:
            return parse_pose(text.decode("ascii"))
        except UnicodeDecodeError:
            return None

