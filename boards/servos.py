"""The servo catalogue: one record per Dynamixel model, its control table asked by item name.

A model's record is its e-manual page in data: the control table (the only source
of addresses), resolution, range, no-load speed, stall torque, baud codes, protocol,
factory defaults, and the roles code asks for (`m.role("goal")`, `m.item("led")`)
instead of addresses. Code branches on a model's protocol or family, never on its
name, so a new model of a known family is one row of `MODELS`. Boards validate
against it; the Dynamixel backend, the bus scan, the bus budget and both simulators
read it. (The device emulators in `polypod.emulators` keep their own copy of the
e-manuals on purpose: they stand in for the servos and must not share a mistake
with the driver.) Sources, model by model: docs/hardware.md, "Servo models".
Data only, standard library only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType


@dataclass(frozen=True)
class Item:
    """One control-table item, as `polypod servo read|write` names it (the e-manual's
    name in snake case). `lo`..`hi` is what the servo accepts (None: read-only)."""
    name: str
    addr: int
    size: int
    eeprom: bool           # EEPROM: kept at power-off; a 2.0 servo takes writes only with torque off
    lo: int | None = None
    hi: int | None = None
    signed: bool = False
    unit: str = ""         # what one count is
    sign_bit: int | None = None   # sign and magnitude: this bit set = the other direction (AX speed, load)

    @property
    def writable(self) -> bool:
        return self.lo is not None

    @property
    def position(self) -> bool:
        """An angle in ticks from 0 (goal, present, the angle limits): shown about the centre."""
        return self.name in POSITION_ITEMS


# the items that are servo angles in ticks counted from 0
POSITION_ITEMS = frozenset({"cw_angle_limit", "ccw_angle_limit", "goal_position", "present_position",
                            "min_position_limit", "max_position_limit"})
# status return level (both protocols): which instructions get a status packet back
STATUS_RETURN_LEVELS = {0: "ping only", 1: "ping and read", 2: "every instruction"}

# What code asks for, by family: role -> item name. A role a family lacks is absent.
ROLES = {
    "ax": {"model_number": "model_number", "id": "id", "baud": "baud_rate", "return_delay": "return_delay_time",
           "status_return": "status_return_level", "torque_enable": "torque_enable", "goal": "goal_position",
           "present": "present_position", "min_limit": "cw_angle_limit", "max_limit": "ccw_angle_limit",
           "speed_limit": "moving_speed", "voltage": "present_voltage", "temperature": "present_temperature",
           "present_speed": "present_speed", "present_load": "present_load", "torque_limit": "torque_limit",
           "shutdown": "shutdown"},
    "x": {"model_number": "model_number", "id": "id", "baud": "baud_rate", "return_delay": "return_delay_time",
          "status_return": "status_return_level", "torque_enable": "torque_enable", "goal": "goal_position",
          "present": "present_position", "min_limit": "min_position_limit", "max_limit": "max_position_limit",
          "speed_limit": "profile_velocity", "voltage": "present_input_voltage",
          "temperature": "present_temperature", "present_speed": "present_velocity",
          "present_load": "present_load", "hardware_error": "hardware_error_status", "bus_watchdog": "bus_watchdog",
          "operating_mode": "operating_mode", "drive_mode": "drive_mode", "homing_offset": "homing_offset",
          "profile_acceleration": "profile_acceleration", "protocol_type": "protocol_type", "shutdown": "shutdown"},
}
# where a model senses current instead of load, its present_current plays the load's role
_LOAD_BY_CURRENT = "present_current"

POSITION_MODE = 3          # Protocol 2.0 operating mode: position control (the loop's mode)


@dataclass(frozen=True)
class ServoModel:
    name: str              # as boards spell it, e.g. ax12a, xl330_m288
    product: str           # as ROBOTIS spells it
    number: int            # model number register
    family: str            # the control-table family: "ax" (Protocol 1.0) | "x" (Protocol 2.0: X series, MX (2.0))
    protocol: int          # 1 (1.0) | 2 (2.0)
    items: MappingProxyType   # name -> Item: the e-manual's control table
    range_deg: float       # joint range about the centre, either way (position mode)
    ticks_per_deg: float
    centre_ticks: int
    max_ticks: int
    speed_deg_s: float     # no-load speed at `rated_v`
    stall_torque_nm: float  # at `rated_v`
    rated_v: float         # the supply the speed and torque are given at
    baud_codes: MappingProxyType    # bps -> baud_rate register code (the rates dynamixel-sdk can set)
    operating_modes: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))   # code -> name
    defaults: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))   # item -> factory value
    manual: str = ""       # the e-manual page the record is written from

    def item(self, name: str) -> Item:
        return self.items[name]

    def role(self, role: str) -> Item | None:
        """The item playing `role` (ROLES), or None where this model has none (an AX
        has no hardware error register)."""
        name = ROLES[self.family].get(role)
        if role == "present_load" and name not in self.items:
            name = _LOAD_BY_CURRENT
        return self.items.get(name) if name else None

    @property
    def position_size(self) -> int:
        return self.role("present").size

    @property
    def ticks_per_rad(self) -> float:
        return self.ticks_per_deg * 180.0 / math.pi

    @property
    def resolution_deg(self) -> float:
        """One tick, in degrees: what a present-position read is quantised to."""
        return 1.0 / self.ticks_per_deg

    @property
    def speed_unit_deg_s(self) -> float:
        """One count of the speed limit (AX moving speed, X profile velocity), in deg/s."""
        return _unit_scale(self.role("speed_limit")) * 6.0     # rpm -> deg/s


def _unit_scale(it: Item) -> float:
    return float(it.unit.split(" ", 1)[0])


def _items(*rows) -> MappingProxyType:
    return MappingProxyType({r[0]: Item(*r) for r in rows})


def _frozen(d: dict) -> MappingProxyType:
    return MappingProxyType(dict(d))


# ------------------------------------------------------------------ the AX family (Protocol 1.0)
# AX-12A and AX-18A share one control table (e-manual). 1023 = 100 % of the maximum torque.
AX_TABLE = _items(
    ("model_number", 0, 2, True), ("firmware_version", 2, 1, True), ("id", 3, 1, True, 0, 253),
    ("baud_rate", 4, 1, True, 0, 254), ("return_delay_time", 5, 1, True, 0, 254, False, "2 us"),
    ("cw_angle_limit", 6, 2, True, 0, 1023, False, "0.29 deg"), ("ccw_angle_limit", 8, 2, True, 0, 1023, False, "0.29 deg"),
    ("temperature_limit", 11, 1, True, 0, 100, False, "1 deg C"), ("min_voltage_limit", 12, 1, True, 50, 250, False, "0.1 V"),
    ("max_voltage_limit", 13, 1, True, 50, 250, False, "0.1 V"),
    ("max_torque", 14, 2, True, 0, 1023, False, "0.0978 %"),
    ("status_return_level", 16, 1, True, 0, 2), ("alarm_led", 17, 1, True, 0, 127), ("shutdown", 18, 1, True, 0, 127),
    ("torque_enable", 24, 1, False, 0, 1), ("led", 25, 1, False, 0, 1),
    ("cw_compliance_margin", 26, 1, False, 0, 255), ("ccw_compliance_margin", 27, 1, False, 0, 255),
    ("cw_compliance_slope", 28, 1, False, 0, 254), ("ccw_compliance_slope", 29, 1, False, 0, 254),
    ("goal_position", 30, 2, False, 0, 1023, False, "0.29 deg"),
    ("moving_speed", 32, 2, False, 0, 1023, False, "0.111 rpm"),
    ("torque_limit", 34, 2, False, 0, 1023, False, "0.0978 %"),
    ("present_position", 36, 2, False, None, None, False, "0.29 deg"),
    ("present_speed", 38, 2, False, None, None, False, "0.111 rpm", 10),     # bit 10: clockwise
    ("present_load", 40, 2, False, None, None, False, "0.1 %", 10),
    ("present_voltage", 42, 1, False, None, None, False, "0.1 V"),
    ("present_temperature", 43, 1, False, None, None, False, "1 deg C"), ("registered", 44, 1, False),
    ("moving", 46, 1, False), ("lock", 47, 1, False, 0, 1), ("punch", 48, 2, False, 32, 1023),
)
# Register codes of the baud rates the SDK can set (AX: 2 Mbps / (v + 1), rounded in the e-manual)
AX_BAUD_CODES = _frozen({1_000_000: 1, 500_000: 3, 400_000: 4, 250_000: 7, 200_000: 9, 115_200: 16,
                         57_600: 34, 19_200: 103, 9_600: 207})
AX_DEFAULTS = {"id": 1, "baud_rate": 1, "return_delay_time": 250, "cw_angle_limit": 0, "ccw_angle_limit": 1023,
               "temperature_limit": 70, "min_voltage_limit": 60, "max_voltage_limit": 140, "max_torque": 1023,
               "status_return_level": 2, "alarm_led": 36, "shutdown": 36, "cw_compliance_margin": 1,
               "ccw_compliance_margin": 1, "cw_compliance_slope": 32, "ccw_compliance_slope": 32, "punch": 32}
# 0..1023 over 300 deg (centre 512)
_AX = dict(family="ax", protocol=1, items=AX_TABLE, range_deg=150.0, ticks_per_deg=1023 / 300, centre_ticks=512,
           max_ticks=1023, baud_codes=AX_BAUD_CODES, defaults=_frozen(AX_DEFAULTS))


# ------------------------------------------------------------------ the X family (Protocol 2.0)
# The X series' table (XL430-W250 e-manual), which MX-28 and MX-64 with Protocol 2.0
# firmware share item for item where they have the item. Per model: `_x_table` below.
def _x_rows(*, load: bool, current: tuple[int, str] | None, volts: tuple[int, int], velocity_max: int,
            drive_mode_max: int, backup: bool, acceleration_limit: bool = False) -> list[tuple]:
    lo_v, hi_v = volts
    rows = [
        ("model_number", 0, 2, True), ("model_information", 2, 4, True), ("firmware_version", 6, 1, True),
        ("id", 7, 1, True, 0, 252), ("baud_rate", 8, 1, True, 0, 7),
        ("return_delay_time", 9, 1, True, 0, 254, False, "2 us"),
        ("drive_mode", 10, 1, True, 0, drive_mode_max), ("operating_mode", 11, 1, True, 0, 16),
        ("secondary_id", 12, 1, True, 0, 255), ("protocol_type", 13, 1, True, 1, 2),
        ("homing_offset", 20, 4, True, -1044479, 1044479, True, "0.088 deg"),
        ("moving_threshold", 24, 4, True, 0, 1023, False, "0.229 rpm"),
        ("temperature_limit", 31, 1, True, 0, 100, False, "1 deg C"),
        ("max_voltage_limit", 32, 2, True, lo_v, hi_v, False, "0.1 V"),
        ("min_voltage_limit", 34, 2, True, lo_v, hi_v, False, "0.1 V"),
        ("pwm_limit", 36, 2, True, 0, 885, False, "0.113 %"),
        ("velocity_limit", 44, 4, True, 0, velocity_max, False, "0.229 rpm"),
        ("max_position_limit", 48, 4, True, 0, 4095, False, "0.088 deg"),
        ("min_position_limit", 52, 4, True, 0, 4095, False, "0.088 deg"),
        ("shutdown", 63, 1, True, 0, 255),
        ("torque_enable", 64, 1, False, 0, 1), ("led", 65, 1, False, 0, 1), ("status_return_level", 68, 1, False, 0, 2),
        ("registered_instruction", 69, 1, False), ("hardware_error_status", 70, 1, False),
        ("velocity_i_gain", 76, 2, False, 0, 16383), ("velocity_p_gain", 78, 2, False, 0, 16383),
        ("position_d_gain", 80, 2, False, 0, 16383), ("position_i_gain", 82, 2, False, 0, 16383),
        ("position_p_gain", 84, 2, False, 0, 16383),
        ("feedforward_2nd_gain", 88, 2, False, 0, 16383), ("feedforward_1st_gain", 90, 2, False, 0, 16383),
        # 1..127 x 20 ms; 0 switches it off; -1 once it has fired (torque off until it is written again)
        ("bus_watchdog", 98, 1, False, 0, 127, True, "20 ms"),
        ("goal_pwm", 100, 2, False, -885, 885, True, "0.113 %"),
        ("goal_velocity", 104, 4, False, -velocity_max, velocity_max, True, "0.229 rpm"),
        ("profile_acceleration", 108, 4, False, 0, 32767, False, "214.577 rev/min2"),
        ("profile_velocity", 112, 4, False, 0, 32767, False, "0.229 rpm"),
        ("goal_position", 116, 4, False, 0, 4095, False, "0.088 deg"), ("realtime_tick", 120, 2, False, None, None,
                                                                          False, "1 ms"),
        ("moving", 122, 1, False), ("moving_status", 123, 1, False),
        ("present_pwm", 124, 2, False, None, None, True, "0.113 %"),
        ("present_velocity", 128, 4, False, None, None, True, "0.229 rpm"),
        ("present_position", 132, 4, False, None, None, True, "0.088 deg"),
        ("velocity_trajectory", 136, 4, False, None, None, True, "0.229 rpm"),
        ("position_trajectory", 140, 4, False, None, None, True, "0.088 deg"),
        ("present_input_voltage", 144, 2, False, None, None, False, "0.1 V"),
        ("present_temperature", 146, 1, False, None, None, False, "1 deg C"),
    ]
    if load:
        rows.append(("present_load", 126, 2, False, None, None, True, "0.1 %"))
    if current:
        top, unit = current
        rows += [("current_limit", 38, 2, True, 0, top, False, unit),
                 ("goal_current", 102, 2, False, -top, top, True, unit),
                 ("present_current", 126, 2, False, None, None, True, unit)]
    if acceleration_limit:
        rows.append(("acceleration_limit", 40, 4, True, 0, 32767, False, "214.577 rev/min2"))
    if backup:      # firmware that keeps a backup of its EEPROM (Startup Configuration, Backup Ready)
        rows += [("startup_configuration", 60, 1, True, 0, 3), ("backup_ready", 147, 1, False)]
    return sorted(rows, key=lambda r: r[1])


def _x_table(**kw) -> MappingProxyType:
    return _items(*_x_rows(**kw))


X_OPERATING_MODES = {1: "velocity", 3: "position", 4: "extended position", 16: "PWM"}
X_CURRENT_OPERATING_MODES = {0: "current", 1: "velocity", 3: "position", 4: "extended position",
                             5: "current-based position", 16: "PWM"}
X_BAUD_CODES = _frozen({9_600: 0, 57_600: 1, 115_200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5, 4_000_000: 6})
X_DEFAULTS = {"id": 1, "baud_rate": 1, "return_delay_time": 250, "drive_mode": 0, "operating_mode": 3,
              "secondary_id": 255, "protocol_type": 2, "homing_offset": 0, "moving_threshold": 10,
              "max_position_limit": 4095, "min_position_limit": 0, "status_return_level": 2, "bus_watchdog": 0}
# 0..4095: 4096 pulses a revolution (centre 2048)
_X = dict(family="x", protocol=2, range_deg=180.0, ticks_per_deg=4096 / 360, centre_ticks=2048, max_ticks=4095,
          baud_codes=X_BAUD_CODES)


def _x_defaults(**own) -> MappingProxyType:
    return _frozen({**X_DEFAULTS, **own})


_XL430_TABLE = dict(load=True, current=None, volts=(60, 140), velocity_max=1023, backup=True)
_XL430_DEFAULTS = dict(temperature_limit=72, max_voltage_limit=140, min_voltage_limit=60, pwm_limit=885,
                       shutdown=52)
_XL330_TABLE = dict(load=False, current=(1750, "1 mA"), volts=(31, 70), velocity_max=2047, drive_mode_max=13,
                    backup=True)
_XL330_DEFAULTS = dict(temperature_limit=70, max_voltage_limit=70, min_voltage_limit=35, pwm_limit=885,
                       current_limit=1750, shutdown=52)

MODELS: dict[str, ServoModel] = {m.name: m for m in (
    ServoModel("ax12a", "AX-12A", 12, speed_deg_s=354.0, stall_torque_nm=1.5, rated_v=12.0,
               manual="emanual.robotis.com/docs/en/dxl/ax/ax-12a/", **_AX),        # 59 rpm
    ServoModel("ax18a", "AX-18A", 18, speed_deg_s=582.0, stall_torque_nm=1.8, rated_v=12.0,
               manual="emanual.robotis.com/docs/en/dxl/ax/ax-18a/", **_AX),        # 97 rpm
    ServoModel("xl430", "XL430-W250", 1060, items=_x_table(drive_mode_max=13, **_XL430_TABLE),
               speed_deg_s=342.0, stall_torque_nm=1.4, rated_v=11.1, operating_modes=_frozen(X_OPERATING_MODES),
               defaults=_x_defaults(velocity_limit=265, position_p_gain=640, position_i_gain=0,
                                    position_d_gain=4000, velocity_p_gain=100, velocity_i_gain=1000,
                                    **_XL430_DEFAULTS),
               manual="emanual.robotis.com/docs/en/dxl/x/xl430-w250/", **_X),     # 57 rpm
    # one axis of the dual-axis 2XL430-W250: the XL430's table and drive, its own drive-mode range and
    # gain defaults (the e-manual's values, which polypod does not record: a dump shows none for them)
    ServoModel("2xl430", "2XL430-W250", 1090, items=_x_table(drive_mode_max=5, **_XL430_TABLE),
               speed_deg_s=342.0, stall_torque_nm=1.4, rated_v=11.1, operating_modes=_frozen(X_OPERATING_MODES),
               defaults=_x_defaults(**_XL430_DEFAULTS),
               manual="emanual.robotis.com/docs/en/dxl/x/2xl430-w250/", **_X),   # 57 rpm
    ServoModel("xl330_m288", "XL330-M288-T", 1200, items=_x_table(**_XL330_TABLE),
               speed_deg_s=618.0, stall_torque_nm=0.52, rated_v=5.0,
               operating_modes=_frozen(X_CURRENT_OPERATING_MODES),
               defaults=_x_defaults(velocity_limit=445, **_XL330_DEFAULTS),
               manual="emanual.robotis.com/docs/en/dxl/x/xl330-m288/", **_X),    # 103 rpm
    ServoModel("xl330_m077", "XL330-M077-T", 1190, items=_x_table(**_XL330_TABLE),
               speed_deg_s=2298.0, stall_torque_nm=0.215, rated_v=5.0,
               operating_modes=_frozen(X_CURRENT_OPERATING_MODES),
               defaults=_x_defaults(velocity_limit=1620, **_XL330_DEFAULTS),
               manual="emanual.robotis.com/docs/en/dxl/x/xl330-m077/", **_X),    # 383 rpm
    ServoModel("xm430_w350", "XM430-W350-T", 1020,
               items=_x_table(load=False, current=(1193, "2.69 mA"), volts=(95, 160), velocity_max=1023,
                              drive_mode_max=13, backup=True),
               speed_deg_s=276.0, stall_torque_nm=4.1, rated_v=12.0,
               operating_modes=_frozen(X_CURRENT_OPERATING_MODES),
               defaults=_x_defaults(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95,
                                    pwm_limit=885, current_limit=1193, velocity_limit=200, shutdown=52),
               manual="emanual.robotis.com/docs/en/dxl/x/xm430-w350/", **_X),    # 46 rpm
    ServoModel("xc430_w240", "XC430-W240-T", 1080,
               items=_x_table(load=True, current=None, volts=(65, 140), velocity_max=1023, drive_mode_max=13,
                              backup=True),
               speed_deg_s=420.0, stall_torque_nm=1.9, rated_v=12.0, operating_modes=_frozen(X_OPERATING_MODES),
               defaults=_x_defaults(temperature_limit=80, max_voltage_limit=140, min_voltage_limit=65,
                                    pwm_limit=885, velocity_limit=306, shutdown=52),
               manual="emanual.robotis.com/docs/en/dxl/x/xc430-w240/", **_X),    # 70 rpm
    ServoModel("mx28", "MX-28 (2.0)", 30,
               items=_x_table(load=True, current=None, volts=(95, 160), velocity_max=1023, drive_mode_max=5,
                              backup=False, acceleration_limit=True),
               speed_deg_s=330.0, stall_torque_nm=2.5, rated_v=12.0, operating_modes=_frozen(X_OPERATING_MODES),
               defaults=_x_defaults(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95,
                                    pwm_limit=885, velocity_limit=230, acceleration_limit=32767, shutdown=52),
               manual="emanual.robotis.com/docs/en/dxl/mx/mx-28-2/", **_X),      # 55 rpm
    ServoModel("mx64", "MX-64 (2.0)", 311,
               items=_x_table(load=False, current=(1941, "3.36 mA"), volts=(95, 160), velocity_max=1023,
                              drive_mode_max=5, backup=False, acceleration_limit=True),
               speed_deg_s=378.0, stall_torque_nm=6.0, rated_v=12.0,
               operating_modes=_frozen(X_CURRENT_OPERATING_MODES),
               defaults=_x_defaults(temperature_limit=80, max_voltage_limit=160, min_voltage_limit=95,
                                    pwm_limit=885, current_limit=1941, velocity_limit=285,
                                    acceleration_limit=32767, shutdown=52),
               manual="emanual.robotis.com/docs/en/dxl/mx/mx-64-2/", **_X),      # 63 rpm
)}
MODEL_BY_NUMBER = {m.number: m.name for m in MODELS.values()}
SERVO_BAUDS = sorted({b for m in MODELS.values() for b in m.baud_codes})   # the rates a servo can be set to


def by_number(model_number: int | None) -> ServoModel | None:
    name = MODEL_BY_NUMBER.get(model_number if model_number is not None else -1)
    return MODELS[name] if name else None


def product(model_number: int | None) -> str:
    """'AX-12A (model 12)' for a known model number, else 'model N'."""
    m = by_number(model_number)
    return f"{m.product} (model {model_number})" if m else f"model {model_number}"


def known_products() -> str:
    return ", ".join(m.product for m in MODELS.values())

