"""The servo catalogue: what each supported Dynamixel model is, from its e-manual.

One source for every servo fact: the joint range a board may use, the resolution
(ticks per degree, centre, top), the protocol, the no-load speed, the baud-rate
codes and the control-table addresses. Boards validate against it; the Dynamixel
backend, the bus scan, the bus budget and both simulators read it. (The device
emulators in `polypod.emulators` keep their own copy of the e-manual on purpose:
they stand in for the servos and must not share a mistake with the driver.)
Data only, standard library only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# ------------------------------------------------------------------ control tables (e-manual)
# AX-12A, Protocol 1.0
AX_MODEL_NUMBER, AX_ID, AX_BAUD, AX_RETURN_DELAY = 0, 3, 4, 5
AX_CW_LIMIT, AX_CCW_LIMIT, AX_STATUS_RETURN = 6, 8, 16
AX_TORQUE_ENABLE, AX_GOAL_POSITION, AX_MOVING_SPEED = 24, 30, 32
AX_PRESENT_POSITION, AX_PRESENT_VOLTAGE, AX_PRESENT_TEMPERATURE = 36, 42, 43

# XL430-W250 and 2XL430-W250, Protocol 2.0
XL_MODEL_NUMBER, XL_ID, XL_BAUD, XL_RETURN_DELAY, XL_DRIVE_MODE, XL_OPERATING_MODE = 0, 7, 8, 9, 10, 11
XL_PROTOCOL_TYPE, XL_HOMING_OFFSET, XL_MAX_POSITION_LIMIT, XL_MIN_POSITION_LIMIT = 13, 20, 48, 52
XL_TORQUE_ENABLE, XL_STATUS_RETURN, XL_HARDWARE_ERROR = 64, 68, 70
XL_PROFILE_ACCELERATION, XL_PROFILE_VELOCITY, XL_GOAL_POSITION = 108, 112, 116
XL_PRESENT_POSITION, XL_PRESENT_VOLTAGE, XL_PRESENT_TEMPERATURE = 132, 144, 146
XL_POSITION_MODE = 3

# Register codes of the baud rates the SDK can set (AX: 2 Mbps / (v + 1), rounded in the e-manual)
AX_BAUD_CODES = {1_000_000: 1, 500_000: 3, 400_000: 4, 250_000: 7, 200_000: 9, 115_200: 16, 57_600: 34,
                 19_200: 103, 9_600: 207}
XL_BAUD_CODES = {9_600: 0, 57_600: 1, 115_200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5, 4_000_000: 6}


@dataclass(frozen=True)
class ServoModel:
    name: str              # as boards spell it: ax12a | xl430 | 2xl430
    product: str           # as ROBOTIS spells it
    number: int            # model number register
    protocol: int          # 1 (1.0) | 2 (2.0)
    range_deg: float       # joint range about the centre, either way (position mode)
    speed_deg_s: float     # no-load speed
    ticks_per_deg: float
    centre_ticks: int
    max_ticks: int
    baud_codes: dict
    id_addr: int
    baud_addr: int
    return_delay_addr: int
    status_return_addr: int
    torque_enable_addr: int
    goal_addr: int
    position_size: int
    present_addr: int
    voltage_addr: int
    voltage_size: int
    temperature_addr: int
    min_limit_addr: int
    max_limit_addr: int
    limit_size: int
    speed_addr: int
    speed_size: int
    hardware_error_addr: int | None

    @property
    def ticks_per_rad(self) -> float:
        return self.ticks_per_deg * 180.0 / math.pi

    @property
    def resolution_deg(self) -> float:
        """One tick, in degrees: what a present-position read is quantised to."""
        return 1.0 / self.ticks_per_deg


# AX-12A: 0..1023 over 300 deg (centre 512), 59 rpm at 12 V.
_AX = dict(protocol=1, range_deg=150.0, speed_deg_s=354.0, ticks_per_deg=1023 / 300, centre_ticks=512,
           max_ticks=1023, baud_codes=AX_BAUD_CODES, id_addr=AX_ID, baud_addr=AX_BAUD,
           return_delay_addr=AX_RETURN_DELAY, status_return_addr=AX_STATUS_RETURN,
           torque_enable_addr=AX_TORQUE_ENABLE, goal_addr=AX_GOAL_POSITION, position_size=2,
           present_addr=AX_PRESENT_POSITION, voltage_addr=AX_PRESENT_VOLTAGE, voltage_size=1,
           temperature_addr=AX_PRESENT_TEMPERATURE, min_limit_addr=AX_CW_LIMIT, max_limit_addr=AX_CCW_LIMIT,
           limit_size=2, speed_addr=AX_MOVING_SPEED, speed_size=2, hardware_error_addr=None)
# XL430-W250 (and each axis of a 2XL430-W250): 0..4095 over 360 deg (centre 2048), 57 rpm at 11.1 V.
_XL = dict(protocol=2, range_deg=180.0, speed_deg_s=342.0, ticks_per_deg=4095 / 360, centre_ticks=2048,
           max_ticks=4095, baud_codes=XL_BAUD_CODES, id_addr=XL_ID, baud_addr=XL_BAUD,
           return_delay_addr=XL_RETURN_DELAY, status_return_addr=XL_STATUS_RETURN,
           torque_enable_addr=XL_TORQUE_ENABLE, goal_addr=XL_GOAL_POSITION, position_size=4,
           present_addr=XL_PRESENT_POSITION, voltage_addr=XL_PRESENT_VOLTAGE, voltage_size=2,
           temperature_addr=XL_PRESENT_TEMPERATURE, min_limit_addr=XL_MIN_POSITION_LIMIT,
           max_limit_addr=XL_MAX_POSITION_LIMIT, limit_size=4, speed_addr=XL_PROFILE_VELOCITY, speed_size=4,
           hardware_error_addr=XL_HARDWARE_ERROR)
MODELS: dict[str, ServoModel] = {
    "ax12a": ServoModel("ax12a", "AX-12A", 12, **_AX),
    "xl430": ServoModel("xl430", "XL430-W250", 1060, **_XL),
    "2xl430": ServoModel("2xl430", "2XL430-W250", 1090, **_XL),
}
MODEL_BY_NUMBER = {m.number: m.name for m in MODELS.values()}


def product(model_number: int | None) -> str:
    """'AX-12A (model 12)' for a known model number, else 'model N'."""
    name = MODEL_BY_NUMBER.get(model_number or -1)
    return f"{MODELS[name].product} (model {model_number})" if name else f"model {model_number}"
