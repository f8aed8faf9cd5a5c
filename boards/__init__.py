"""Board files: one TOML file per robot, turned into validated, immutable config.

A board is data, never code: every value the firmware and the backends use comes from
here.  Degrees in the file, radians in the config (fields ending `_rad`).  Loading
validates everything and fails with ONE line naming the file, the key and what is
allowed (`BoardError`).  Standard library only.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

BOARDS_DIR = Path(__file__).resolve().parent
ROLES = ("body_yaw", "body_pitch", "leg_yaw", "leg_lift")
CONTROLLER_MODES = ("open", "feedback", "model", "seek")
SERVO_POLICIES = ("stop", "log")
# Joint range of each servo model, in degrees about its centre (position mode).
SERVO_RANGE_DEG = {"ax12a": 150.0, "xl430": 180.0, "2xl430": 180.0}
SERVO_PROTOCOL = {"ax12a": 1, "xl430": 2, "2xl430": 2}
# No-load speed (e-manual): AX-12A 59 rpm at 12 V, XL430-W250 57 rpm at 11.1 V.
SERVO_SPEED_DEG_S = {"ax12a": 354.0, "xl430": 342.0, "2xl430": 342.0}
A_V_CAP_DEG = 50.0  # paper: above 50 deg the modules collide
DEFAULT_THRESHOLD_COUNTS = 50  # paper: a reading below 50 counts is contact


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
class Gait:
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
    model: str         # ax12a | xl430 | 2xl430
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
    i2c_bus: int | str
    i2c_clock_hz: float
    error_budget_s: float
    chips: tuple[Chip, ...]


@dataclass(frozen=True)
class Board:
    name: str
    description: str
    modules: int
    geometry: Geometry
    gait: Gait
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


# ---------------------------------------------------------------- schema
# Each key: (type, default or REQUIRED, check, "what is allowed").
REQUIRED = object()


def _pos(v):
    return v > 0


def _nonneg(v):
    return v >= 0


_ANY = (lambda v: True, "")
SCHEMA: dict[str, dict[str, tuple]] = {
    "robot": {
        "name": (str, REQUIRED, *_ANY),
        "modules": (int, REQUIRED, lambda v: 2 <= v <= 16, "an integer from 2 to 16"),
        "description": (str, "", *_ANY),
    },
    "geometry": {
        "segment_length_m": (float, REQUIRED, _pos, "a length > 0 in metres"),
        "leg_pivot_lateral_m": (float, REQUIRED, _pos, "a length > 0 in metres"),
        "h_l1_m": (float, REQUIRED, _pos, "a length > 0 in metres"),
        "h_l2_m": (float, REQUIRED, _pos, "a length > 0 in metres"),
        "d_l_m": (float, REQUIRED, _nonneg, "a length >= 0 in metres"),
        "h_l_m": (float, REQUIRED, _nonneg, "a length >= 0 in metres"),
        "belly_clearance_m": (float, REQUIRED, _nonneg, "a length >= 0 in metres"),
        "leg_pitch_max_deg": (float, 60.0, lambda v: 0 < v <= 90, "an angle in (0, 90] degrees"),
        "module_mass_kg": (float, REQUIRED, _pos, "a mass > 0 in kg"),
        "leg_mass_kg": (float, REQUIRED, _pos, "a mass > 0 in kg"),
    },
    "gait": {
        "period_s": (float, REQUIRED, _pos, "a period > 0 seconds"),
        "xi": (float, 1.0, _pos, "a number of spatial waves > 0"),
        "duty_factor": (float, 0.5, lambda v: 0 < v < 1, "a fraction strictly between 0 and 1"),
        "body_amplitude_deg": (float, 30.0, lambda v: 0 <= v <= 90, "an angle from 0 to 90 degrees"),
        "leg_amplitude_deg": (float, 30.0, lambda v: 0 <= v <= 90, "an angle from 0 to 90 degrees"),
        "lift_angle_deg": (float, REQUIRED, lambda v: 0 <= v <= 150, "an angle from 0 to 150 degrees"),
        "lift_lead_s": (float, 0.0, _nonneg, "a time >= 0 seconds"),
        "vertical_phase_deg": (float, 0.0, lambda v: -360 <= v <= 360, "an angle from -360 to 360 degrees"),
    },
    "controller": {
        "mode": (str, "feedback", lambda v: v in CONTROLLER_MODES, "one of " + ", ".join(CONTROLLER_MODES)),
        "k_p_deg": (float, 90.0, _nonneg, "a gain >= 0 degrees"),
        "gamma_0": (float, 1.0, lambda v: 0 <= v <= 1, "a contact ratio from 0 to 1"),
        "a_v_start_deg": (float, 0.0, _nonneg, "an angle >= 0 degrees"),
        "a_v_min_deg": (float, 0.0, _nonneg, "an angle >= 0 degrees"),
        "a_v_max_deg": (float, A_V_CAP_DEG, lambda v: 0 <= v <= A_V_CAP_DEG,
                        f"an angle from 0 to {A_V_CAP_DEG:g} degrees (the modules collide above)"),
        "update_every_cycles": (float, 1.0, lambda v: v == 0.5 or (v >= 1 and v == int(v)),
                                "0.5 or a whole number of cycles >= 1"),
        "open_a_v_deg": (float, 0.0, lambda v: 0 <= v <= A_V_CAP_DEG, f"an angle from 0 to {A_V_CAP_DEG:g} degrees"),
    },
    "loop": {
        "rate_hz": (float, REQUIRED, lambda v: 0 < v <= 1000, "a rate > 0 and <= 1000 Hz"),
        "ramp_s": (float, 2.0, _nonneg, "a time >= 0 seconds"),
        "stop_ramp_s": (float, 1.0, _nonneg, "a time >= 0 seconds"),
    },
    "safety": {
        "tracking_error_deg": (float, 20.0, _pos, "an angle > 0 degrees"),
        "tracking_time_s": (float, 0.5, _pos, "a time > 0 seconds"),
        "stuck_transitions": (int, 8, lambda v: v >= 2, "an integer >= 2"),
        "min_voltage_v": (float, 9.5, _nonneg, "a voltage >= 0"),
        "on_servo_error": (str, "stop", lambda v: v in SERVO_POLICIES, "one of " + ", ".join(SERVO_POLICIES)),
    },
    "bus": {
        "device": (str, REQUIRED, *_ANY),
        "baud": (int, 1000000, _pos, "a baud rate > 0"),
        "latency_ms": (float, 1.0, _nonneg, "a time >= 0 milliseconds"),
        "error_budget_s": (float, 0.5, _pos, "a time > 0 seconds"),
        "sync_read_present": (bool, False, *_ANY),
    },
    "sensors": {
        "i2c_bus": ((int, str), 1, *_ANY),
        "i2c_clock_hz": (float, 100000.0, _pos, "a clock > 0 Hz"),
        "error_budget_s": (float, 0.5, _pos, "a time > 0 seconds"),
        "chips": (dict, REQUIRED, *_ANY),
    },
    "chip": {
        "address": (int, REQUIRED, lambda v: 0x5A <= v <= 0x5D, "an MPR121 address 0x5A..0x5D"),
    },
    "joint": {
        "model": (str, REQUIRED, lambda v: v in SERVO_RANGE_DEG, "one of " + ", ".join(SERVO_RANGE_DEG)),
        "bus": (str, REQUIRED, *_ANY),
        "id": (int, REQUIRED, lambda v: 0 <= v <= 252, "an ID from 0 to 252"),
        "orientation": (int, 1, lambda v: v in (1, -1), "+1 or -1"),
        "min_deg": (float, REQUIRED, *_ANY),
        "max_deg": (float, REQUIRED, *_ANY),
    },
    "leg": {
        "chip": (str, REQUIRED, *_ANY),
        "electrode": (int, REQUIRED, lambda v: 0 <= v <= 11, "an electrode from 0 to 11"),
    },
}
TOP_LEVEL = ("robot", "geometry", "gait", "controller", "loop", "safety", "buses", "sensors", "legs", "joints")


class _Reader:
    """Checks tables against SCHEMA; every failure is one BoardError line."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, message: str) -> BoardError:
        return BoardError(f"{self.path}: {key}: {message}")

    def table(self, raw: Any, key: str) -> dict:
        if not isinstance(raw, dict):
            raise self.fail(key, f"must be a table, got {_show(raw)}")
        return raw

    def section(self, raw: dict, schema_name: str, key: str) -> dict:
        schema = SCHEMA[schema_name]
        raw = self.table(raw, key)
        for k in raw:
            if k not in schema:
                raise self.fail(f"{key}.{k}", "unknown key; allowed: " + ", ".join(schema))
        out = {}
        for k, (typ, default, check, allowed) in schema.items():
            full = f"{key}.{k}"
            if k not in raw:
                if default is REQUIRED:
                    raise self.fail(full, "missing; add it" + (f" ({allowed})" if allowed else ""))
                out[k] = default
                continue
            v = raw[k]
            out[k] = self.value(v, typ, full, allowed)
            if not check(out[k]):
                raise self.fail(full, f"{_show(v)} is not allowed; use {allowed}")
        return out

    def value(self, v: Any, typ, key: str, allowed: str):
        types = typ if isinstance(typ, tuple) else (typ,)
        if bool in types:
            if not isinstance(v, bool):
                raise self.fail(key, f"{_show(v)} has the wrong type; use true or false")
            return v
        if isinstance(v, bool):  # TOML true/false is never a number here
            raise self.fail(key, f"{_show(v)} has the wrong type; use {allowed or _type_name(types)}")
        if float in types and isinstance(v, int):
            return float(v)
        if not isinstance(v, types):
            raise self.fail(key, f"{_show(v)} has the wrong type; use {allowed or _type_name(types)}")
        if isinstance(v, float) and not math.isfinite(v):
            raise self.fail(key, f"{_show(v)} is not a finite number")
        return v


def _show(v: Any) -> str:
    return repr(v) if not isinstance(v, dict) else "a table"


def _type_name(types) -> str:
    names = {int: "an integer", float: "a number", str: "a string", dict: "a table"}
    return " or ".join(names.get(t, t.__name__) for t in types)


# ---------------------------------------------------------------- loading
def board_names() -> list[str]:
    return sorted(p.stem for p in BOARDS_DIR.glob("*.toml") if not p.stem.endswith(".calibration"))


def resolve(name_or_path: str) -> Path:
    """A shipped board name or a path to a .toml file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise BoardError(f"{name_or_path}: no such board file; give a path to a .toml board or one of: "
                             + ", ".join(board_names()))
        return p
    candidate = BOARDS_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        raise BoardError(f"unknown board {name_or_path!r}; valid boards: " + ", ".join(board_names())
                         + " (or a path to a .toml file)")
    return candidate


def calibration_path_for(board_path: Path) -> Path:
    return board_path.with_name(board_path.stem + ".calibration.toml")


def load_board(name_or_path: str, overrides: Iterable[str] = (), calibration: str | None = None) -> Board:
    """Load, override (`section.key=value`), validate and freeze a board."""
    path = resolve(name_or_path)
    text = path.read_bytes()
    try:
        raw = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise BoardError(f"{path}: not valid TOML: {e}") from None
    for item in overrides:
        apply_override(raw, item, str(path))
    cal_path = Path(calibration) if calibration else calibration_path_for(path)
    cal_raw, cal_bytes = {}, b""
    if cal_path.is_file():
        cal_bytes = cal_path.read_bytes()
        try:
            cal_raw = tomllib.loads(cal_bytes.decode("utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise BoardError(f"{cal_path}: not valid TOML: {e}") from None
    elif calibration:
        raise BoardError(f"{cal_path}: calibration file not found; check the path or omit it")
    board = build_board(raw, str(path), cal_raw, str(cal_path) if cal_bytes else "")
    over_hash = hashlib.sha256(("\n".join(overrides)).encode()).hexdigest() if overrides else ""
    return _replace(board, board_sha256=hashlib.sha256(text + over_hash.encode()).hexdigest()[:16],
                    calibration_sha256=hashlib.sha256(cal_bytes).hexdigest()[:16] if cal_bytes else "")


def _replace(board: Board, **kw) -> Board:
    from dataclasses import replace
    return replace(board, **kw)


def apply_override(raw: dict, item: str, path: str) -> None:
    """`--set gait.period_s=3` style: the value is parsed as TOML, else taken as a string."""
    if "=" not in item:
        raise BoardError(f"--set {item}: expected section.key=value, e.g. gait.period_s=3")
    key, text = (s.strip() for s in item.split("=", 1))
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise BoardError(f"--set {item}: expected section.key=value, e.g. gait.period_s=3")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    node = raw
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise BoardError(f"{path}: --set {key}: {p} is not a table")
    node[parts[-1]] = value


def build_board(raw: dict, path: str, cal: dict | None = None, cal_path: str = "") -> Board:
    r = _Reader(path)
    for k in raw:
        if k not in TOP_LEVEL:
            raise r.fail(k, "unknown section; allowed: " + ", ".join(TOP_LEVEL))
    for k in ("robot", "geometry", "gait", "loop", "buses", "sensors", "legs", "joints"):
        if k not in raw:
            raise r.fail(k, f"missing section [{k}]; add it (see README, Board files)")
    robot = r.section(raw["robot"], "robot", "robot")
    geo = r.section(raw["geometry"], "geometry", "geometry")
    gait = r.section(raw["gait"], "gait", "gait")
    ctl = r.section(raw.get("controller", {}), "controller", "controller")
    loop = r.section(raw["loop"], "loop", "loop")
    safety = r.section(raw.get("safety", {}), "safety", "safety")
    n = robot["modules"]
    rad = math.radians

    if ctl["a_v_min_deg"] > ctl["a_v_max_deg"]:
        raise r.fail("controller.a_v_min_deg", "must not exceed controller.a_v_max_deg")
    if not ctl["a_v_min_deg"] <= ctl["a_v_start_deg"] <= ctl["a_v_max_deg"]:
        raise r.fail("controller.a_v_start_deg", "must lie within [a_v_min_deg, a_v_max_deg]")

    buses = []
    for bname, braw in r.table(raw["buses"], "buses").items():
        b = r.section(braw, "bus", f"buses.{bname}")
        buses.append(Bus(bname, b["device"], b["baud"], b["latency_ms"], b["error_budget_s"], b["sync_read_present"]))
    if not buses:
        raise r.fail("buses", "no bus declared; add a [buses.NAME] table with a device")

    sens = r.section(raw["sensors"], "sensors", "sensors")
    chips = []
    for cname, craw in r.table(sens["chips"], "sensors.chips").items():
        c = r.section(craw, "chip", f"sensors.chips.{cname}")
        if any(ch.address == c["address"] for ch in chips):
            raise r.fail(f"sensors.chips.{cname}.address", f"0x{c['address']:02X} is used by another chip; "
                         "each MPR121 needs its own address")
        chips.append(Chip(cname, c["address"]))
    if not chips or len(chips) > 4:
        raise r.fail("sensors.chips", "declare 1 to 4 MPR121 chips")
    sensors = Sensors(sens["i2c_bus"], sens["i2c_clock_hz"], sens["error_budget_s"], tuple(chips))

    cal = cal or {}
    cr = _Reader(cal_path or path)
    for k in cal:
        if k not in ("offsets_deg", "thresholds_counts", "meta"):
            raise cr.fail(k, "unknown section; allowed: offsets_deg, thresholds_counts, meta")
    offsets = cr.table(cal.get("offsets_deg", {}), "offsets_deg")
    thresholds = cr.table(cal.get("thresholds_counts", {}), "thresholds_counts")

    joints_raw = r.table(raw["joints"], "joints")
    expected = [f"{role}_{i}" for i in range(1, n + 1) for role in ROLES]
    for k in joints_raw:
        if k not in expected:
            raise r.fail(f"joints.{k}", f"unknown joint; a {n}-module board has " + _span(expected))
    for k in offsets:
        if k not in expected:
            raise cr.fail(f"offsets_deg.{k}", f"the board has no joint {k}; joints are " + _span(expected))
    joints, ids = [], {}
    for name in expected:
        if name not in joints_raw:
            raise r.fail(f"joints.{name}", "missing; every module needs " + ", ".join(f"{x}_i" for x in ROLES))
        j = r.section(joints_raw[name], "joint", f"joints.{name}")
        key = f"joints.{name}"
        if j["bus"] not in {b.name for b in buses}:
            raise r.fail(f"{key}.bus", f"{j['bus']!r} is not a declared bus; buses: "
                         + ", ".join(b.name for b in buses))
        if j["model"] == "ax12a" and j["id"] == 253:
            raise r.fail(f"{key}.id", "an AX-12A must never have ID 253")
        other = ids.get((j["bus"], j["id"]))
        if other:
            raise r.fail(f"{key}.id", f"ID {j['id']} on bus {j['bus']} is already {other}; give each servo its own ID")
        ids[(j["bus"], j["id"])] = name
        span = SERVO_RANGE_DEG[j["model"]]
        for lim in ("min_deg", "max_deg"):
            if not -span <= j[lim] <= span:
                raise r.fail(f"{key}.{lim}", f"{j[lim]:g} is outside the {j['model']} range; "
                             f"use -{span:g}..{span:g} degrees about centre")
        if j["min_deg"] >= j["max_deg"]:
            raise r.fail(f"{key}.min_deg", "must be below max_deg")
        off = offsets.get(name, 0.0)
        off = cr.value(off, float, f"offsets_deg.{name}", "an angle in degrees")
        if abs(off) > 30.0:
            raise cr.fail(f"offsets_deg.{name}", f"{off:g} is too large; an offset is within +-30 degrees "
                          "(re-run polypod calibrate zero)")
        role, module = name.rsplit("_", 1)
        joints.append(Joint(name, role, int(module), j["model"], j["bus"], j["id"], j["orientation"],
                            rad(j["min_deg"]), rad(j["max_deg"]), rad(off)))

    legs_raw = r.table(raw["legs"], "legs")
    leg_names = [f"{s}{i}" for s in "LR" for i in range(1, n + 1)]
    for k in legs_raw:
        if k not in leg_names:
            raise r.fail(f"legs.{k}", f"unknown leg; a {n}-module board has legs " + _span(leg_names))
    for k in thresholds:
        if k not in leg_names:
            raise cr.fail(f"thresholds_counts.{k}", "the board has no leg " + k + "; legs are " + _span(leg_names))
    legs, used = [], {}
    chip_names = {c.name for c in chips}
    for name in leg_names:
        if name not in legs_raw:
            raise r.fail(f"legs.{name}", "leg without electrode; add " + name + ' = { chip = "...", electrode = N }')
        lg = r.section(legs_raw[name], "leg", f"legs.{name}")
        if lg["chip"] not in chip_names:
            raise r.fail(f"legs.{name}.chip", f"{lg['chip']!r} is not a declared chip; chips: " + ", ".join(sorted(chip_names)))
        slot = (lg["chip"], lg["electrode"])
        if slot in used:
            raise r.fail(f"legs.{name}.electrode", f"electrode {lg['electrode']} of chip {lg['chip']} is "
                         f"already used by {used[slot]}; give each leg its own electrode")
        used[slot] = name
        th = cr.value(thresholds.get(name, DEFAULT_THRESHOLD_COUNTS), int, f"thresholds_counts.{name}",
                      "an integer count")
        if not 0 < th < 1024:
            raise cr.fail(f"thresholds_counts.{name}", f"{th} is not allowed; use 1..1023 counts")
        legs.append(Leg(name, name[0], int(name[1:]), lg["chip"], lg["electrode"], th))

    # One lift motor and one shoulder motor per module (this robot): one leg up at a
    # time, theta_r = -theta_l: both hold only at D = 0.5 (NOTES.md, "Leg lift").
    if gait["duty_factor"] != 0.5:
        raise r.fail("gait.duty_factor", f"{gait['duty_factor']:g} is not allowed: with one leg_lift and one "
                     "leg_yaw motor per module the gait needs 0.5")

    return Board(
        name=robot["name"], description=robot["description"], modules=n,
        geometry=Geometry(geo["segment_length_m"], geo["leg_pivot_lateral_m"], geo["h_l1_m"], geo["h_l2_m"],
                          geo["d_l_m"], geo["h_l_m"], geo["belly_clearance_m"], rad(geo["leg_pitch_max_deg"]),
                          geo["module_mass_kg"], geo["leg_mass_kg"]),
        gait=Gait(gait["period_s"], gait["xi"], gait["duty_factor"], rad(gait["body_amplitude_deg"]),
                  rad(gait["leg_amplitude_deg"]), rad(gait["lift_angle_deg"]), gait["lift_lead_s"],
                  rad(gait["vertical_phase_deg"])),
        controller=Controller(ctl["mode"], rad(ctl["k_p_deg"]), ctl["gamma_0"], rad(ctl["a_v_start_deg"]),
                              rad(ctl["a_v_min_deg"]), rad(ctl["a_v_max_deg"]), ctl["update_every_cycles"],
                              rad(ctl["open_a_v_deg"])),
        loop=Loop(loop["rate_hz"], loop["ramp_s"], loop["stop_ramp_s"]),
        safety=Safety(rad(safety["tracking_error_deg"]), safety["tracking_time_s"], safety["stuck_transitions"],
                      safety["min_voltage_v"], safety["on_servo_error"]),
        buses=tuple(buses), sensors=sensors, joints=tuple(joints), legs=tuple(legs),
        path=path, calibration_path=cal_path, raw=raw,
    )


def _span(names: list[str]) -> str:
    return f"{names[0]}..{names[-1]}" if len(names) > 6 else ", ".join(names)


# ---------------------------------------------------------------- calibration writing
def format_calibration(offsets_deg: dict[str, float], thresholds_counts: dict[str, int], meta: dict[str, str]) -> str:
    """The calibration file's text (format: README, "Calibration file")."""
    lines = ["# polypod calibration file: written by `polypod calibrate`; safe to edit by hand.", "", "[meta]"]
    lines += [f'{k} = "{v}"' for k, v in sorted(meta.items())]
    lines += ["", "[offsets_deg]  # servo angle = centre + orientation x (joint angle + offset)"]
    lines += [f"{k} = {v:.3f}" for k, v in offsets_deg.items()]
    lines += ["", "[thresholds_counts]  # filtered counts below this are contact"]
    lines += [f"{k} = {int(v)}" for k, v in thresholds_counts.items()]
    return "\n".join(lines) + "\n"
