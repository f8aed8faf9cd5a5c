"""A backend with no world, for firmware tests and the firmware's own benchmark.

Joints reach their goals at once; each leg reports the contact state a pattern
function gives (default: the ideal pattern it is told, i.e. gamma = 1); the clock is
virtual and only advances when the firmware sleeps, or by `write_s` at each joint
write (a slow tick, to test overruns).
"""
from __future__ import annotations

from polypod.hal.interfaces import CONTACT, NO_CONTACT, ContactReading, Hal


class ManualClock:
    def __init__(self, start_s: float = 0.0):
        self.t = start_s

    def now_s(self) -> float:
        return self.t

    def sleep_until(self, deadline_s: float) -> None:
        self.t = max(self.t, deadline_s)

    def advance(self, dt_s: float) -> None:
        self.t += dt_s


class _Joints:
    def __init__(self, n: int, clock, write_s: float):
        self.present = [0.0] * n
        self.writes = 0
        self.clock, self.write_s = clock, write_s

    def read(self):
        return list(self.present)

    def write(self, goals_rad):
        self.present = list(goals_rad)
        self.writes += 1
        if self.write_s:
            self.clock.advance(self.write_s)


class _Contacts:
    def __init__(self, hal: "LoopbackHal"):
        self.hal = hal

    def read(self) -> ContactReading:
        states = self.hal.pattern(self.hal.clock.now_s())
        counts = [3 if s == CONTACT else 220 if s == NO_CONTACT else None for s in states]
        return ContactReading(list(states), counts, self.hal.sensor_fault)


class LoopbackHal(Hal):
    def __init__(self, board, pattern=None, clock=None, write_s: float = 0.0):
        """`write_s` > 0 needs a clock with `advance()` (the default ManualClock)."""
        n_legs = len(board.legs)
        clock = clock or ManualClock()
        super().__init__(board, clock, _Joints(len(board.joints), clock, write_s), None, is_simulated=True)
        self.contacts = _Contacts(self)
        self.pattern = pattern or (lambda t_s: [CONTACT] * n_legs)
        self.sensor_fault: str | None = None
        self.lifecycle: list[str] = []

    def configure(self):
        self.lifecycle.append("configure")

    def activate(self):
        self.lifecycle.append("activate")

    def deactivate(self):
        self.lifecycle.append("deactivate")

    def close(self):
        self.lifecycle.append("close")
