"""The board file's schema: every key, its type, default, check and what is allowed.

`Reader` checks a table against it; every failure is one `BoardError` line naming
the file and the key.
"""
from __future__ import annotations

import math
from typing import Any

from polypod.boards.config import BoardError
from polypod.boards.servos import MODELS

CONTROLLER_MODES = ("open", "feedback", "model", "seek")   # the firmware's controller table has these keys
SERVO_POLICIES = ("stop", "log")
A_V_CAP_DEG = 50.0  # paper: above 50 deg the modules collide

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
        "rate_hz": (float, REQUIRED, lambda v: 1 <= v <= 1000, "a rate from 1 to 1000 Hz"),
        "ramp_s": (float, 2.0, lambda v: 0 <= v <= 60, "a time from 0 to 60 seconds"),
        "stop_ramp_s": (float, 1.0, lambda v: 0 <= v <= 60, "a time from 0 to 60 seconds"),
    },
    "safety": {
        "tracking_error_deg": (float, 20.0, lambda v: 0 < v <= 180, "an angle > 0 and <= 180 degrees"),
        "tracking_time_s": (float, 0.5, lambda v: 0 < v <= 10, "a time > 0 and <= 10 seconds"),
        "stuck_transitions": (int, 8, lambda v: v >= 2, "an integer >= 2"),
        "min_voltage_v": (float, 9.5, lambda v: 0 <= v <= 30, "a voltage from 0 to 30 V"),
        "on_servo_error": (str, "stop", lambda v: v in SERVO_POLICIES, "one of " + ", ".join(SERVO_POLICIES)),
    },
    "bus": {
        "device": (str, REQUIRED, *_ANY),
        "baud": (int, 1000000, _pos, "a baud rate > 0"),
        "latency_ms": (float, 1.0, lambda v: 0 <= v <= 100, "a time from 0 to 100 milliseconds"),
        "error_budget_s": (float, 0.5, lambda v: 0 < v <= 10, "a time > 0 and <= 10 seconds"),
        "sync_read_present": (bool, False, *_ANY),
    },
    "sensors": {
        "i2c_bus": ((int, str), 1, *_ANY),
        "i2c_clock_hz": (float, 100000.0, lambda v: 1e4 <= v <= 3.4e6, "a clock from 10000 to 3400000 Hz"),
        "error_budget_s": (float, 0.5, lambda v: 0 < v <= 10, "a time > 0 and <= 10 seconds"),
        "chips": (dict, REQUIRED, *_ANY),
    },
    "chip": {
        "address": (int, REQUIRED, lambda v: 0x5A <= v <= 0x5D, "an MPR121 address 0x5A..0x5D"),
    },
    "joint": {
        "model": (str, REQUIRED, lambda v: v in MODELS, "one of " + ", ".join(MODELS)),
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


class Reader:
    """Checks tables against SCHEMA; every failure is one BoardError line."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, message: str) -> BoardError:
        return BoardError(f"{self.path}: {key}: {message}")

    def table(self, raw: Any, key: str) -> dict:
        if not isinstance(raw, dict):
            raise self.fail(key, f"must be a table, got {show(raw)}")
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
        return v


def show(v: Any) -> str:
    return repr(v) if not isinstance(v, dict) else "a table"


def type_name(types) -> str:
    names = {int: "an integer", float: "a number", str: "a string", dict: "a table"}
    return " or ".join(names.get(t, t.__name__) for t in types)
