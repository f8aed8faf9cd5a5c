"""Loading a board: a shipped name or a path, `--set` overrides, validation, freezing.

`build_board` turns the parsed board file (and its calibration table) into a
`Board`; every failure is one `BoardError` line naming the file, the key and what
is allowed.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Iterable

from polypod.boards.calibration import (calibration_path_for, check_calibration,
                                        parse_calibration, span)
from polypod.boards.config import (Board, BoardError, Bus, Chip, Controller, GaitSection, Geometry, Joint, Leg, Loop,
                                   Safety, Sensors, ROLES)
from polypod.boards.schema import SCHEMA, TOO_DEEP, TOP_LEVEL, Reader, one_line, parse_toml
from polypod.boards.sensors import SENSORS
from polypod.boards.servos import MODELS

BOARDS_DIR = Path(__file__).resolve().parent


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


def load_board(name_or_path: str, overrides: Iterable[str] = (), calibration: str | None = None) -> Board:
    """Load, override (`section.key=value`), validate and freeze a board."""
    path = resolve(name_or_path)
    text = path.read_bytes()
    try:
        raw = parse_toml(text.decode("utf-8"), str(path))
    except UnicodeDecodeError as e:
        raise BoardError(f"{path}: not valid TOML: {e}") from None
    for item in overrides:
        apply_override(raw, item, str(path))
    cal_path = Path(calibration) if calibration else calibration_path_for(path)
    if calibration and not cal_path.is_file():
        raise BoardError(f"{cal_path}: calibration file not found; check the path or omit it")
    cal_raw, cal_bytes = parse_calibration(cal_path)
    try:
        board = build_board(raw, str(path), cal_raw, str(cal_path) if cal_bytes else "")
    except BoardError as e:
        raise _blame_override(e, str(path), overrides) from None
    over_hash = hashlib.sha256(("\n".join(overrides)).encode()).hexdigest() if overrides else ""
    return replace(board, board_sha256=hashlib.sha256(text + over_hash.encode()).hexdigest()[:16],
                    calibration_sha256=hashlib.sha256(cal_bytes).hexdigest()[:16] if cal_bytes else "")


def _clip(item: str) -> str:
    """A --set item for a one-line message: escaped, and cut short when long."""
    item = one_line(item)
    return item if len(item) <= 80 else item[:77] + "..."


def _blame_override(e: BoardError, path: str, overrides: Iterable[str]) -> BoardError:
    """A value refused because of a `--set` says `--set`, not the file it did not come from."""
    text = str(e)
    if not text.startswith(path + ": "):
        return e
    rest = text[len(path) + 2:]
    key = rest.split(":", 1)[0]
    for item in overrides:
        k = item.split("=", 1)[0].strip()
        if key == k or key.startswith(k + ".") or k.startswith(key + "."):
            return BoardError(f"--set {_clip(item)}: {rest}")
    return e


def apply_override(raw: dict, item: str, path: str) -> None:
    """`--set gait.period_s=3` style: the value is parsed as TOML, else taken as a string."""
    shown = _clip(item)
    if "=" not in item:
        raise BoardError(f"--set {shown}: expected section.key=value, e.g. gait.period_s=3")
    key, text = (s.strip() for s in item.split("=", 1))
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise BoardError(f"--set {shown}: expected section.key=value, e.g. gait.period_s=3")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    except RecursionError:
        raise BoardError(f"--set {shown}: {TOO_DEEP}") from None
    node = raw
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise BoardError(f"{path}: --set {key}: {p} is not a table")
    node[parts[-1]] = value


def build_board(raw: dict, path: str, cal: dict | None = None, cal_path: str = "") -> Board:
    r = Reader(path)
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

    buses = _buses(r, raw["buses"])
    sensors = _sensors(r, raw["sensors"])
    joints = _joints(r, raw["joints"], n, buses)
    legs = _legs(r, raw["legs"], n, sensors)

    # One lift motor and one shoulder motor per module (this robot): one leg up at a
    # time, theta_r = -theta_l: both hold only at D = 0.5 (firmware/CONVENTIONS.md, "Gait").
    if gait["duty_factor"] != 0.5:
        raise r.fail("gait.duty_factor", f"{gait['duty_factor']:g} is not allowed: with one leg_lift and one "
                     "leg_yaw motor per module the gait needs 0.5")

    # the calibration file: its one validator, then its values into the joints and legs
    offsets_deg, thresholds = check_calibration(cal or {}, cal_path or path, [j.name for j in joints],
                                              [leg.name for leg in legs], sensors.model)
    joints = [replace(j, offset_rad=rad(offsets_deg[j.name])) for j in joints]
    legs = [replace(leg, threshold_counts=thresholds[leg.name]) for leg in legs]

    return Board(
        name=robot["name"], description=robot["description"], modules=n,
        geometry=Geometry(geo["segment_length_m"], geo["leg_pivot_lateral_m"], geo["h_l1_m"], geo["h_l2_m"],
                          geo["d_l_m"], geo["h_l_m"], geo["belly_clearance_m"], rad(geo["leg_pitch_max_deg"]),
                          geo["module_mass_kg"], geo["leg_mass_kg"]),
        gait=GaitSection(gait["period_s"], gait["xi"], gait["duty_factor"], rad(gait["body_amplitude_deg"]),
                         rad(gait["leg_amplitude_deg"]), rad(gait["lift_angle_deg"]), gait["lift_lead_s"],
                         rad(gait["vertical_phase_deg"])),
        controller=Controller(ctl["mode"], rad(ctl["k_p_deg"]), ctl["gamma_0"], rad(ctl["a_v_start_deg"]),
                              rad(ctl["a_v_min_deg"]), rad(ctl["a_v_max_deg"]), ctl["update_every_cycles"],
                              rad(ctl["open_a_v_deg"])),
        loop=Loop(loop["rate_hz"], loop["ramp_s"], loop["stop_ramp_s"], loop["realtime_priority"],
                  tuple(loop["cpu_affinity"])),
        safety=Safety(rad(safety["tracking_error_deg"]), safety["tracking_time_s"], safety["stuck_transitions"],
                      safety["min_voltage_v"], safety["on_servo_error"]),
        buses=buses, sensors=sensors, joints=tuple(joints), legs=tuple(legs),
        path=path, calibration_path=cal_path, raw=raw,
    )


def _buses(r: Reader, raw) -> tuple[Bus, ...]:
    buses = []
    for bname, braw in r.table(raw, "buses").items():
        b = r.section(braw, "bus", f"buses.{bname}")
        buses.append(Bus(bname, b["driver"], b["device"], b["baud"], b["latency_ms"], b["error_budget_s"],
                         b["sync_read_present"]))
    if not buses:
        raise r.fail("buses", "no bus declared; add a [buses.NAME] table with a device")

    return tuple(buses)


def _sensors(r: Reader, raw) -> Sensors:
    """The [sensors] table: the keys every toe sensor has, then its driver's own (the
    catalogue record's schema), its chips at the addresses that sensor can have."""
    driver = _sensor_driver(r, raw)
    model = SENSORS[driver]
    sens = r.section(raw, "sensors", "sensors", extra=model.settings)
    chips = []
    addresses = ", ".join(f"0x{a:02X}" for a in model.addresses)
    for cname, craw in r.table(sens["chips"], "sensors.chips").items():
        c = r.section(craw, "chip", f"sensors.chips.{cname}")
        if c["address"] not in model.addresses:
            raise r.fail(f"sensors.chips.{cname}.address", f"0x{c['address']:02X} is not an address a "
                         f"{model.name} can have; use {addresses}")
        if any(ch.address == c["address"] for ch in chips):
            raise r.fail(f"sensors.chips.{cname}.address", f"0x{c['address']:02X} is used by another chip; "
                         f"each {model.name} needs its own address")
        chips.append(Chip(cname, c["address"]))
    if not chips or len(chips) > len(model.addresses):
        raise r.fail("sensors.chips", f"declare 1 to {len(model.addresses)} {model.name} chips")
    settings = {k: sens[k] for k in model.settings}
    return Sensors(driver, sens["i2c_bus"], sens["i2c_clock_hz"], sens["error_budget_s"], tuple(chips), settings)


def _sensor_driver(r: Reader, raw) -> str:
    typ, default, check, allowed = SCHEMA["sensors"]["driver"]
    value = r.table(raw, "sensors").get("driver", default)
    value = r.value(value, typ, "sensors.driver", allowed)
    if not check(value):
        raise r.fail("sensors.driver", f"{value!r} is not allowed; use {allowed}")
    return value



def _joints(r: Reader, raw, n: int, buses) -> list[Joint]:
    rad = math.radians
    joints_raw = r.table(raw, "joints")
    expected = [f"{role}_{i}" for i in range(1, n + 1) for role in ROLES]
    for k in joints_raw:
        if k not in expected:
            raise r.fail(f"joints.{k}", f"unknown joint; a {n}-module board has " + span(expected))
    joints, ids = [], {}
    for name in expected:
        if name not in joints_raw:
            raise r.fail(f"joints.{name}", "missing; every module needs " + ", ".join(f"{x}_i" for x in ROLES))
        j = r.section(joints_raw[name], "joint", f"joints.{name}")
        key = f"joints.{name}"
        if j["bus"] not in {b.name for b in buses}:
            raise r.fail(f"{key}.bus", f"{j['bus']!r} is not a declared bus; buses: "
                         + ", ".join(b.name for b in buses))
        other = ids.get((j["bus"], j["id"]))
        if other:
            raise r.fail(f"{key}.id", f"ID {j['id']} on bus {j['bus']} is already {other}; give each servo its own ID")
        ids[(j["bus"], j["id"])] = name
        range_deg = MODELS[j["model"]].range_deg
        for lim in ("min_deg", "max_deg"):
            if not -range_deg <= j[lim] <= range_deg:
                raise r.fail(f"{key}.{lim}", f"{j[lim]:g} is outside the {j['model']} range; "
                             f"use -{range_deg:g}..{range_deg:g} degrees about centre")
        if j["min_deg"] >= j["max_deg"]:
            raise r.fail(f"{key}.min_deg", "must be below max_deg")
        role, module = name.rsplit("_", 1)
        joints.append(Joint(name, role, int(module), j["model"], j["bus"], j["id"], j["orientation"],
                            rad(j["min_deg"]), rad(j["max_deg"]), 0.0))

    return joints


def _legs(r: Reader, raw, n: int, sensors) -> list[Leg]:
    legs_raw = r.table(raw, "legs")
    leg_names = [f"{s}{i}" for s in "LR" for i in range(1, n + 1)]
    for k in legs_raw:
        if k not in leg_names:
            raise r.fail(f"legs.{k}", f"unknown leg; a {n}-module board has legs " + span(leg_names))
    legs, used = [], {}
    chip_names = {c.name for c in sensors.chips}
    model = sensors.model
    for name in leg_names:
        if name not in legs_raw:
            raise r.fail(f"legs.{name}", "leg without electrode; add " + name + ' = { chip = "...", electrode = N }')
        lg = r.section(legs_raw[name], "leg", f"legs.{name}")
        if lg["chip"] not in chip_names:
            raise r.fail(f"legs.{name}.chip", f"{lg['chip']!r} is not a declared chip; chips: " + ", ".join(sorted(chip_names)))
        if lg["electrode"] >= model.channels:
            raise r.fail(f"legs.{name}.electrode", f"{lg['electrode']} is not an input of the {model.name}; use "
                         f"0..{model.channels - 1}")
        slot = (lg["chip"], lg["electrode"])
        if slot in used:
            raise r.fail(f"legs.{name}.electrode", f"electrode {lg['electrode']} of chip {lg['chip']} is "
                         f"already used by {used[slot]}; give each leg its own electrode")
        used[slot] = name
        legs.append(Leg(name, name[0], int(name[1:]), lg["chip"], lg["electrode"],
                        model.default_threshold_counts))

    return legs
