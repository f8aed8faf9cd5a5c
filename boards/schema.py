"""The board file's schema: every key, its type, default, check and what is allowed.

`Reader` checks a table against it; every failure is one `BoardError` line naming
the file and the key.
"""
from __future__ import annotations

import math
import tomllib
import unicodedata
from typing import Any

from polypod.boards.config import BoardError
from polypod.boards.sensors import DEFAULT_SENSOR, SENSORS
from polypod.boards.servos import MODELS

CONTROLLER_MODES = ("open", "feedback", "model", "seek")   # the firmware's controller table has these keys
SERVO_POLICIES = ("stop", "log")
BUS_DRIVERS = ("dynamixel",)      # the Dynamixel backend (hal.dynamixel) drives every servo of the catalogue
A_V_CAP_DEG = 50.0  # paper: above 50 deg the modules collide

# Each key: (type, default or REQUIRED, check, "what is allowed").
REQUIRED = object()


def _length(lo: float, hi: float) -> tuple:
    """A length a robot of this kind can have: from a few millimetres to a metre or two."""
    return lambda v: lo <= v <= hi, f"a length from {lo:g} to {hi:g} metres"


def _mass(lo: float, hi: float) -> tuple:
    return lambda v: lo <= v <= hi, f"a mass from {lo:g} to {hi:g} kg"


_A_V = (lambda v: 0 <= v <= A_V_CAP_DEG, f"an angle from 0 to {A_V_CAP_DEG:g} degrees")
_BAUDS = sorted({b for m in MODELS.values() for b in m.baud_codes})   # what the servos can be set to
_ANY = (lambda v: True, "")
SCHEMA: dict[str, dict[str, tuple]] = {
    "robot": {
        "name": (str, REQUIRED, *_ANY),
        "modules": (int, REQUIRED, lambda v: 2 <= v <= 16, "an integer from 2 to 16"),
        "description": (str, "", *_ANY),
    },
    "geometry": {
        "segment_length_m": (float, REQUIRED, *_length(0.01, 2.0)),
        "leg_pivot_lateral_m": (float, REQUIRED, *_length(0.005, 1.0)),
        "h_l1_m": (float, REQUIRED, *_length(0.005, 1.0)),
        "h_l2_m": (float, REQUIRED, *_length(0.005, 1.0)),
        "d_l_m": (float, REQUIRED, *_length(0.0, 1.0)),
        "h_l_m": (float, REQUIRED, *_length(0.0, 0.5)),
        "belly_clearance_m": (float, REQUIRED, *_length(0.0, 0.5)),
        "leg_pitch_max_deg": (float, 60.0, lambda v: 0 < v <= 90, "an angle in (0, 90] degrees"),
        "module_mass_kg": (float, REQUIRED, *_mass(0.01, 50.0)),
        "leg_mass_kg": (float, REQUIRED, *_mass(0.001, 10.0)),
    },
    "gait": {
        "period_s": (float, REQUIRED, lambda v: 0.1 <= v <= 60, "a period from 0.1 to 60 seconds"),
        "xi": (float, 1.0, lambda v: 0 < v <= 10, "a number of spatial waves > 0 and <= 10"),
        "duty_factor": (float, 0.5, lambda v: 0 < v < 1, "a fraction strictly between 0 and 1"),
        "body_amplitude_deg": (float, 30.0, lambda v: 0 <= v <= 90, "an angle from 0 to 90 degrees"),
        "leg_amplitude_deg": (float, 30.0, lambda v: 0 <= v <= 90, "an angle from 0 to 90 degrees"),
        "lift_angle_deg": (float, REQUIRED, lambda v: 0 <= v <= 150, "an angle from 0 to 150 degrees"),
        "lift_lead_s": (float, 0.0, lambda v: 0 <= v <= 10, "a time from 0 to 10 seconds"),
        "vertical_phase_deg": (float, 0.0, lambda v: -360 <= v <= 360, "an angle from -360 to 360 degrees"),
    },
    "controller": {
        "mode": (str, "feedback", lambda v: v in CONTROLLER_MODES, "one of " + ", ".join(CONTROLLER_MODES)),
        "k_p_deg": (float, 90.0, lambda v: 0 <= v <= 360, "a gain from 0 to 360 degrees"),
        "gamma_0": (float, 1.0, lambda v: 0 <= v <= 1, "a contact ratio from 0 to 1"),
        "a_v_start_deg": (float, 0.0, *_A_V),
        "a_v_min_deg": (float, 0.0, *_A_V),
        "a_v_max_deg": (float, A_V_CAP_DEG, lambda v: 0 <= v <= A_V_CAP_DEG,
                        f"an angle from 0 to {A_V_CAP_DEG:g} degrees (the modules collide above)"),
        "update_every_cycles": (float, 1.0, lambda v: v == 0.5 or (1 <= v <= 100 and v == int(v)),
                                "0.5 or a whole number of cycles from 1 to 100"),
        "open_a_v_deg": (float, 0.0, *_A_V),
    },
    "loop": {
        "rate_hz": (float, REQUIRED, lambda v: 1 <= v <= 1000, "a rate from 1 to 1000 Hz"),
        "ramp_s": (float, 2.0, lambda v: 0 <= v <= 60, "a time from 0 to 60 seconds"),
        "stop_ramp_s": (float, 1.0, lambda v: 0 <= v <= 60, "a time from 0 to 60 seconds"),
        "realtime_priority": (int, 50, lambda v: 0 <= v <= 99,
                              "0 (normal scheduling) or a SCHED_FIFO priority from 1 to 99"),
        "cpu_affinity": (list, [], lambda v: all(type(c) is int and 0 <= c < 1024 for c in v),
                         "a list of CPU numbers, e.g. [1]; [] for any CPU"),
    },
    "safety": {
        "tracking_error_deg": (float, 20.0, lambda v: 0 < v <= 180, "an angle > 0 and <= 180 degrees"),
        "tracking_time_s": (float, 0.5, lambda v: 0 < v <= 10, "a time > 0 and <= 10 seconds"),
        "stuck_transitions": (int, 8, lambda v: 2 <= v <= 1000, "an integer from 2 to 1000"),
        "min_voltage_v": (float, 9.5, lambda v: 0 <= v <= 30, "a voltage from 0 to 30 V"),
        "on_servo_error": (str, "stop", lambda v: v in SERVO_POLICIES, "one of " + ", ".join(SERVO_POLICIES)),
    },
    "bus": {
        "driver": (str, "dynamixel", lambda v: v in BUS_DRIVERS, "one of " + ", ".join(BUS_DRIVERS)),
        "device": (str, REQUIRED, *_ANY),
        "baud": (int, 1000000, lambda v: _BAUDS[0] <= v <= _BAUDS[-1],
                 f"a baud rate from {_BAUDS[0]} to {_BAUDS[-1]} (what the servos can be set to)"),
        "latency_ms": (float, 1.0, lambda v: 0 <= v <= 100, "a time from 0 to 100 milliseconds"),
        "error_budget_s": (float, 0.5, lambda v: 0 < v <= 10, "a time > 0 and <= 10 seconds"),
        "sync_read_present": (bool, False, *_ANY),
    },
    "sensors": {
        "driver": (str, DEFAULT_SENSOR, lambda v: v in SENSORS, "a toe sensor: one of " + ", ".join(SENSORS)),
        "i2c_bus": ((int, str), 1, lambda v: isinstance(v, str) or 0 <= v <= 255,
                    "a bus number from 0 to 255 (/dev/i2c-N) or a device path"),
        "i2c_clock_hz": (float, 100000.0, lambda v: 1e4 <= v <= 3.4e6, "a clock from 10000 to 3400000 Hz"),
        "error_budget_s": (float, 0.5, lambda v: 0 < v <= 10, "a time > 0 and <= 10 seconds"),
        "chips": (dict, REQUIRED, *_ANY),
    },
    "chip": {
        "address": (int, REQUIRED, lambda v: 0 <= v <= 0x7F, "a 7-bit I2C address"),
    },
    "joint": {
        "model": (str, REQUIRED, lambda v: v in MODELS, "one of " + ", ".join(MODELS)
                  + " (docs/boards.md lists the models)"),
        "bus": (str, REQUIRED, *_ANY),
        "id": (int, REQUIRED, lambda v: 0 <= v <= 252, "an ID from 0 to 252"),
        "orientation": (int, 1, lambda v: v in (1, -1), "+1 or -1"),
        "min_deg": (float, REQUIRED, *_ANY),
        "max_deg": (float, REQUIRED, *_ANY),
    },
    "leg": {
        "chip": (str, REQUIRED, *_ANY),
        "electrode": (int, REQUIRED, lambda v: 0 <= v <= 255, "the chip's input the toe is wired to"),
    },
}
TOP_LEVEL = ("robot", "geometry", "gait", "controller", "loop", "safety", "buses", "sensors", "legs", "joints")


class Reader:
    """Checks tables against SCHEMA; every failure is one BoardError line."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, message: str) -> BoardError:
        return BoardError(f"{self.path}: {one_line(key)}: {message}")

    def table(self, raw: Any, key: str) -> dict:
        if not isinstance(raw, dict):
            raise self.fail(key, f"must be a table, got {show(raw)}")
        for k in raw:
            if control_character(k):
                raise self.fail(f"{key}.{k}", f"the name has a control character ({control_character(k)}); "
                                "names are printable characters on one line")
        return raw

    def section(self, raw: dict, schema_name: str, key: str, extra: dict | None = None) -> dict:
        """`extra`: keys of a driver's own (its schema, same form) allowed beside the section's."""
        schema = {**SCHEMA[schema_name], **(extra or {})}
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
                raise self.fail(full, f"{show(v)} is not allowed; use {allowed}")
        return out

    def value(self, v: Any, typ, key: str, allowed: str):
        types = typ if isinstance(typ, tuple) else (typ,)
        if bool in types:
            if not isinstance(v, bool):
                raise self.fail(key, f"{show(v)} has the wrong type; use true or false")
            return v
        if isinstance(v, bool):  # TOML true/false is never a number here
            raise self.fail(key, f"{show(v)} has the wrong type; use {allowed or type_name(types)}")
        if float in types and isinstance(v, int):
            return float(v)
        if not isinstance(v, types):
            raise self.fail(key, f"{show(v)} has the wrong type; use {allowed or type_name(types)}")
        if isinstance(v, float) and not math.isfinite(v):
            raise self.fail(key, f"{show(v)} is not a finite number")
        if isinstance(v, str) and control_character(v):
            # a newline in a name would forge log lines ("ERROR: safe stop: ...")
            raise self.fail(key, f"{show(v)} has a control character ({control_character(v)}); use printable "
                            "characters on one line")
        return v


def control_character(text: str) -> str:
    """The first control, format or line-separator character of text as its code point,
    e.g. "U+000A" ("" if none)."""
    for ch in text:
        if unicodedata.category(ch) in ("Cc", "Cf", "Zl", "Zp"):
            return f"U+{ord(ch):04X}"
    return ""


def one_line(text: str) -> str:
    """text as it can go into a one-line message: escaped if it has a control character."""
    return repr(text)[1:-1] if control_character(text) else text


TOO_DEEP = ("nested too deeply to read (arrays or tables hundreds of levels deep); no board, calibration or "
            "study file nests like that: fix it")


def parse_toml(text: str, where: str, error: type = BoardError) -> dict:
    """A TOML document; not TOML, or nested deeper than the parser's stack (it recurses per
    level), is one `error` line naming `where`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{where}: not valid TOML: {e}") from None
    except RecursionError:
        raise error(f"{where}: {TOO_DEEP}") from None


def show(v: Any) -> str:
    """A value for a one-line message: a table by that word, anything long cut short."""
    if isinstance(v, dict):
        return "a table"
    try:
        text = repr(v)
    except RecursionError:                       # a list nested deeper than repr goes
        text = "[" * 40
    return text if len(text) <= 60 else text[:57] + "..."


def type_name(types) -> str:
    names = {int: "an integer", float: "a number", str: "a string", dict: "a table"}
    return " or ".join(names.get(t, t.__name__) for t in types)
