"""HAL interfaces, the contact threshold every backend uses, and the wall clock."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, Sequence

# Contact state of one leg, as the firmware sees it.
CONTACT = 1
NO_CONTACT = 0
UNKNOWN = -1  # not read this tick (I2C error, chip in fault): left out of gamma


def contact_state(counts: int | None, threshold_counts: int, contact_below: bool = True) -> int:
    """THE counts-to-contact decision, shared by every backend (simulators too); its
    polarity is the toe sensor's (`board.sensors.model.contact_below`).

    MPR121 filtered data drops when the toe is grounded (paper: suspended > 200,
    grounded < 5, contact below 50), so there contact is `counts < threshold`; a
    force-sensing resistor's reading rises with the load: `counts > threshold`.
    """
    if counts is None:
        return UNKNOWN
    if contact_below:
        return CONTACT if counts < threshold_counts else NO_CONTACT
    return CONTACT if counts > threshold_counts else NO_CONTACT


def contact_states(counts, thresholds_counts, contact_below: bool = True) -> list[int]:
    """`contact_state` of every toe at once, for a simulator's toes (always read)."""
    if contact_below:
        return [CONTACT if c < t else NO_CONTACT for c, t in zip(counts, thresholds_counts)]
    return [CONTACT if c > t else NO_CONTACT for c, t in zip(counts, thresholds_counts)]


class HalError(RuntimeError):
    """Base of HAL errors; str() is one line naming the device and the fix."""


class HalConfigError(HalError):
    """Misconfiguration found at configure (device missing, permission, model mismatch)."""


class HalFault(HalError):
    """A fault while running (servo silent past its budget, overload under policy stop).

    The loop answers it with a safe stop; `source` names the joint, chip or bus.
    """

    def __init__(self, message: str, source: str = ""):
        super().__init__(message)
        self.source = source


@dataclass
class ContactReading:
    states: list[int]                 # per leg: CONTACT, NO_CONTACT or UNKNOWN
    counts: list[int | None]          # the raw filtered counts they came from (telemetry)
    sensor_fault: str | None = None   # set while a chip is failing past its budget: hold A_v


class Clock(Protocol):
    def now_s(self) -> float:
        """Monotonic time in seconds."""

    def sleep_until(self, deadline_s: float) -> float | None:
        """Return at (or as soon as possible after) `deadline_s`; returns how late it
        woke on the wall clock (s), or None on a virtual clock that is not paced to it."""


class Joints(Protocol):
    def read(self) -> Sequence[float | None]:
        """Present joint angles (rad, joint order); None where not read this tick."""

    def write(self, goals_rad: Sequence[float]) -> None:
        """Goal joint angles (rad, joint order); one bus transaction per protocol."""


class Contacts(Protocol):
    def read(self) -> ContactReading:
        """Contact state of every leg now."""


class MonotonicClock:
    """The wall clock of the robot: time.monotonic and an absolute-deadline sleep."""

    def now_s(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> float:
        delay = deadline_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        return time.monotonic() - deadline_s


@dataclass
class Hal:
    """One object the firmware talks to. Backends subclass it and fill the parts."""

    board: object
    clock: Clock
    joints: Joints
    contacts: Contacts
    is_simulated: bool = True
    _events: list[dict] = field(default_factory=list)

    # lifecycle (ros2_control): the defaults suit a backend with nothing to switch
    def configure(self) -> None:
        """Talk to the devices; raise HalConfigError with one line on misconfiguration."""

    def activate(self) -> None:
        """Torque on; from now on writes move the robot."""

    def deactivate(self) -> None:
        """Torque off. Must be safe to call more than once and after a fault."""

    def close(self) -> None:
        """Release devices (ports, buses)."""

    def read(self) -> tuple[ContactReading, Sequence[float | None]]:
        """The tick's read (ros2_control's): the toe readings, then the present angles."""
        return self.contacts.read(), self.joints.read()

    def emit(self, kind: str, **data) -> None:
        self._events.append({"kind": kind, **data})

    def drain_events(self) -> list[dict]:
        """Non-fatal events since the last call (dropped replies, clamps, health alarms)."""
        out, self._events = self._events, []
        return out

    def health(self) -> dict:
        """Slow-rate readings (voltage, temperature, errors) for telemetry; {} if none."""
        return {}

    def odometry_m(self) -> tuple[float, float] | None:
        """Ground truth (x along the initial heading, y) of the body centre, simulators only."""
        return None

    def head_pose(self) -> tuple[float, ...] | None:
        """The head's pose in the world, (x, y, z metres, qw, qx, qy, qz): the world-to-head
        transform of a recording's /tf. Where it is known (the simulators; on the robot a
        motion-capture feed); None elsewhere."""
        return None
