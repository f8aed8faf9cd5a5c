"""The board's config types: validated, immutable, radians (fields ending `_rad`).

Built by `polypod.boards.loader` from a board file and its calibration file.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

ROLES = ("body_yaw", "body_pitch", "leg_yaw", "leg_lift")


class BoardError(ValueError):
    """A board or calibration file is wrong; str() is one line naming file and key."""


@dataclass(frozen=True)
class Geometry:
    segment_length_m: float
    leg_pivot_lateral_m: float
    h_l1_m: float
    h_l2_m: float
    d_l_m: float
    h_l_m: float
    belly_clearance_m: float
    leg_pitch_max_rad: float
    module_mass_kg: float
    leg_mass_kg: float


@dataclass(frozen=True)
class GaitSection:
    """The board's [gait] section (the firmware's gait is `polypod.firmware.gait.Gait`)."""

    period_s: float
    xi: float
    duty_factor: float
    body_amplitude_rad: float
    leg_amplitude_rad: float
    lift_angle_rad: float
    lift_lead_s: float
    vertical_phase_rad: float


@dataclass(frozen=True)
class Controller:
    mode: str
    k_p_rad: float
    gamma_0: float
    a_v_start_rad: float
    a_v_min_rad: float
    a_v_max_rad: float
    update_every_cycles: float
    open_a_v_rad: float


@dataclass(frozen=True)
class Loop:
    rate_hz: float
    ramp_s: float
    stop_ramp_s: float
    realtime_priority: int = 50          # SCHED_FIFO priority on the wall clock; 0 = normal scheduling
    cpu_affinity: tuple[int, ...] = ()   # CPUs the loop may run on; () = any

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class Safety:
    tracking_error_rad: float
    tracking_time_s: float
    stuck_transitions: int
    min_voltage_v: float
    on_servo_error: str


@dataclass(frozen=True)
class Bus:
    name: str
    driver: str        # the bus's driver: dynamixel
    device: str
    baud: int
    latency_ms: float
    error_budget_s: float
    sync_read_present: bool = False   # read XL430 present positions every tick (one sync read)


@dataclass(frozen=True)
class Joint:
    name: str          # e.g. "body_yaw_3"
    role: str          # one of ROLES
    module: int        # 1..N, from the head
    model: str         # a servo of the catalogue (polypod.boards.servos), e.g. ax12a, 2xl430, xl330_m288
    bus: str
    id: int
    orientation: int   # +1 | -1: servo direction relative to the joint convention
    min_rad: float
    max_rad: float
    offset_rad: float  # from the calibration file (servo = centre + orientation (joint + offset))


@dataclass(frozen=True)
class Chip:
    name: str
    address: int


@dataclass(frozen=True)
class Leg:
    name: str          # "L1".."LN", "R1".."RN"
    side: str          # "L" | "R"
    module: int
    chip: str
    electrode: int
    threshold_counts: int  # from the calibration file (default 50)


@dataclass(frozen=True)
class Sensors:
    driver: str                # a toe sensor of the catalogue (polypod.boards.sensors): mpr121 | ads1115
    i2c_bus: int | str
    i2c_clock_hz: float
    error_budget_s: float
    chips: tuple[Chip, ...]
    settings: dict = field(default_factory=dict, compare=False)   # the driver's own keys (its schema)

    @property
    def model(self):
        """The toe sensor's catalogue record: channels, range, polarity, counts model."""
        from polypod.boards.sensors import SENSORS
        return SENSORS[self.driver]


@dataclass(frozen=True)
class Board:
    name: str
    description: str
    modules: int
    geometry: Geometry
    gait: GaitSection
    controller: Controller
    loop: Loop
    safety: Safety
    buses: tuple[Bus, ...]
    sensors: Sensors
    joints: tuple[Joint, ...]   # module by module, ROLES order: index 4 (i-1) + role
    legs: tuple[Leg, ...]       # L1..LN then R1..RN
    path: str = ""
    calibration_path: str = ""  # "" when no calibration file exists
    board_sha256: str = ""
    calibration_sha256: str = ""
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def leg_names(self) -> tuple[str, ...]:
        return tuple(leg.name for leg in self.legs)

    @property
    def sync_read_present(self) -> bool:
        return any(b.sync_read_present for b in self.buses)

    @property
    def body_length_m(self) -> float:
        return self.modules * self.geometry.segment_length_m

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def bus(self, name: str) -> Bus:
        for b in self.buses:
            if b.name == name:
                return b
        raise KeyError(name)


# ---------------------------------------------------------------- shipped boards
_SHIPPED_DIR = Path(__file__).resolve().parent   # where the shipped board files are (loader.BOARDS_DIR)


def is_shipped(board) -> bool:
    """A board loaded by name from the installed package (read-only: copy it to own it)."""
    return bool(board.path) and Path(board.path).resolve().parent == _SHIPPED_DIR


def check_writable(board) -> None:
    """Refuse, with the fix, to write a calibration beside a shipped board."""
    if is_shipped(board):
        raise BoardError(f"{board.name} is a board shipped inside the installed package, which is read-only: make "
                         f"it yours first with polypod board copy {board.name} PATH (or sudo polypod service "
                         f"install --board {board.name}, which copies it to /etc/polypod), then give --board PATH")
