"""One Dynamixel servo on an open port: its control table by item name, and the
maintenance verbs the tools use (torque, present angle, health, ID, baud, reboot).

The items are the servo catalogue's (`polypod.boards.servos`), read and written in
their units, refused in one line where the servo's table (or, with a board, the
joint) forbids it. `polypod servo`, `calibrate` and `doctor` talk to servos only
through this class and `dynamixel_scan`: no register address outside the driver."""
from __future__ import annotations

import math
from dataclasses import dataclass

from polypod.boards.servos import MODELS, STATUS_RETURN_LEVELS
from polypod.hal.dynamixel_port import SDK_BAUDS
from polypod.hal.dynamixel_table import (AX_STATUS_BIT_NAMES, XL_ALERT, XL_ERROR_NAMES, decode_status, error_names,
                                         health_span, judge, joint_to_ticks, refusal_text, ticks_to_joint,
                                         voltage_span)

READ_RETRIES = 2
LIMIT_ITEMS = {"cw_angle_limit": "min", "min_position_limit": "min", "ccw_angle_limit": "max",
               "max_position_limit": "max"}


class ServoError(ValueError):
    """One line naming the servo and the reason (polypod.cli prints it, exit 2)."""


@dataclass(frozen=True)
class Health:
    """One health read of a servo: present ticks (None if the read did not cover them),
    input voltage, temperature and the hardware errors it reports."""
    ticks: int | None
    voltage_v: float | None
    temperature_c: float | None
    errors: tuple[str, ...]

    def problems(self, min_voltage_v: float) -> list[str]:
        """Its errors and a low input voltage, judged as the loop judges them."""
        return judge(list(self.errors), self.voltage_v, min_voltage_v)


class Servo:
    """One servo on an open port: its ID, protocol, catalogue model (and so its control
    table), and, with a board, the joint it drives."""

    def __init__(self, port, dxl_id: int, model, joint=None, board_path: str = "", protocol: int | None = None):
        self.port, self.id, self.model = port, dxl_id, model
        self.protocol = protocol or model.protocol
        self.table = model.items
        self.joint, self.board_path = joint, board_path

    @classmethod
    def of(cls, port, joint, board_path: str = "") -> "Servo":
        """The servo of a board joint."""
        return cls(port, joint.id, MODELS[joint.model], joint, board_path)

    def where(self) -> str:
        return f"ID {self.id} ({self.model.product}, protocol {self.protocol}.0, {self.port.baud} bps)"

    def item(self, name: str):
        key = name.strip().lower().replace(" ", "_").replace("-", "_")
        if key not in self.table:
            raise ServoError(f"{self.model.product} has no item {name!r}; its items: {', '.join(self.table)}")
        return self.table[key]

    # ---- reading
    def read(self, name: str) -> int:
        it = self.item(name)
        return self.read_items([it])[it.name]

    def read_items(self, items) -> dict[str, int]:
        """{name: value} of `items` (signs decoded), by one read spanning them all."""
        return {it.name: decode(it, raw) for it, raw in zip(items, self.read_raw(items))}

    def read_raw(self, items) -> list[int]:
        """The registers of `items` as stored, by one read spanning them all."""
        lo = min(it.addr for it in items)
        hi = max(it.addr + it.size for it in items)
        raw = self.port.read(self.id, self.protocol, lo, hi - lo, retries=READ_RETRIES)
        if raw is None:
            self._silent("the read of " + ", ".join(it.name for it in items))
        return [(raw >> 8 * (it.addr - lo)) & ((1 << 8 * it.size) - 1) for it in items]

    def try_read(self, name: str) -> int | None:
        try:
            return self.read(name)
        except ServoError:
            return None

    def _silent(self, what: str):
        if self.port.answers_ping(self.id, self.protocol):
            raise ServoError(f"{self.where()} answers pings but not {what}: its status return level may be 0; "
                             f"polypod servo write status_return_level 2 --id {self.id} --yes brings it back")
        raise ServoError(f"{self.where()} did not answer {what}: check its cable and power")

    # ---- checking and writing
    def check(self, name: str, value: int, force: bool = False) -> None:
        """What the servo's table (and the board, unless `force`) forbids: ServoError."""
        it = self.item(name)
        if not it.writable:
            raise ServoError(f"{it.name} of the {self.model.product} is read-only")
        if not it.lo <= value <= it.hi:
            raise ServoError(f"{it.name} of the {self.model.product} takes {it.lo}..{it.hi}, not {value}")
        if it.name == "id":
            raise ServoError("a new ID goes through polypod calibrate set-id, which checks that no other servo "
                             "has it")
        modes = self.model.operating_modes
        if it.name == "operating_mode" and value not in modes:
            raise ServoError("operating_mode takes " + ", ".join(f"{k} ({v})" for k, v in modes.items())
                             + f", not {value}")
        reachable = {b: c for b, c in self.model.baud_codes.items() if b in SDK_BAUDS}
        if it.name == "baud_rate" and value not in reachable.values():
            rate = next((f" ({b} bps)" for b, c in self.model.baud_codes.items() if c == value), "")
            raise ServoError(f"baud_rate code {value}{rate} is not one dynamixel-sdk can talk at: the servo would "
                             "be out of polypod's reach; codes: "
                             + ", ".join(f"{c} ({b} bps)" for b, c in sorted(reachable.items())))
        if it.eeprom and self.protocol == 2 and self.read("torque_enable"):
            raise ServoError(f"{it.name} is in EEPROM, which the {self.model.product} takes only with torque off: "
                             f"polypod servo torque off --id {self.id} first")
        if it.name == "goal_position":
            lo, hi = self.angle_limits()
            if not lo <= value <= hi:
                raise ServoError(f"goal_position {value} is outside the servo's own angle limits {lo}..{hi} "
                                 f"({self.limit_names()})")
        if self.joint is not None and not force and (it.name == "goal_position" or it.name in LIMIT_ITEMS):
            lo, hi = self.joint_ticks()
            side = LIMIT_ITEMS.get(it.name)
            if (side != "max" and value < lo) or (side != "min" and value > hi):
                raise ServoError(f"{it.name} {value} = {self.deg(value):+.1f} deg is beyond {self.joint_limits()}; "
                                 "--force writes it anyway")

    def write(self, name: str, value: int, force: bool = False) -> None:
        """Write after the checks; ServoError with the reason. A reply that does not come
        is not yet a fault: the item is read back (a status return level below 2 answers
        no write, and a reply can be lost)."""
        it = self.item(name)
        self.check(it.name, value, force)
        error = self.port.write_status(self.id, self.protocol, it.addr, it.size, value & ((1 << 8 * it.size) - 1))
        if error is None:
            if it.name == "status_return_level" and value == 0:    # what level 0 looks like: pings only
                done = self.port.read(self.id, self.protocol, it.addr, 1, retries=1) is None \
                    and self.port.answers_ping(self.id, self.protocol)
            else:
                done = self.try_read(it.name) == value
            if done:
                return
            self._silent(f"the write of {it.name}")
        refused = refusal(self.protocol, error)
        if refused:
            raise ServoError(f"{self.where()} refused {it.name} = {value}: {refused}")

    # ---- the maintenance verbs
    def torque(self, on: bool, retries: int = 2) -> bool:
        """Torque on or off, confirmed by the servo's reply."""
        return self.port.write(self.id, self.protocol, self.model.role("torque_enable").addr, 1, int(on),
                               retries=retries)

    def present_ticks(self, retries: int = 2) -> int | None:
        present = self.model.role("present")
        v = self.port.read(self.id, self.protocol, present.addr, present.size, retries=retries)
        return None if v is None else decode_status(self.model, present.addr, present.size, v)[0]

    def joint_deg(self, retries: int = 2, offset: bool = True) -> float | None:
        """The present angle of its board joint, degrees (with the calibrated offset, or without)."""
        ticks = self.present_ticks(retries)
        if ticks is None:
            return None
        joint = self.joint if offset else _without_offset(self.joint)
        return math.degrees(ticks_to_joint(joint, ticks))

    def health(self, with_position: bool = True, retries: int = 2) -> Health | None:
        """Read, decode and name what is wrong: position (if asked), voltage, temperature and
        the hardware errors (1.0: the status byte of the read; 2.0: the hardware error status
        register, read when the status flags an alert). None: no valid reply."""
        m = self.model
        addr, size = health_span(m) if with_position else voltage_span(m)
        value, err = self.port.read_status(self.id, self.protocol, addr, size, retries=retries)
        if value is None:
            return None
        ticks, volt, temp = decode_status(m, addr, size, value)
        hw = 0
        if self.protocol == 2 and err & XL_ALERT:
            bits = self.port.read(self.id, 2, m.role("hardware_error").addr, 1)
            hw = bits if bits is not None else -1
        return Health(ticks, volt, temp, tuple(error_names(self.protocol, err, hw)))

    def set_id(self, new_id: int) -> bool:
        """Renumber: torque off first (a 2.0 servo takes EEPROM writes only with torque off),
        then the ID, confirmed by the servo answering at the new ID and not the old."""
        from polypod.hal.dynamixel_scan import ping_known
        self.torque(False, retries=0)
        # the reply comes from the new ID, which the SDK does not accept: check by pinging
        self.port.write(self.id, self.protocol, self.model.role("id").addr, 1, new_id)
        if ping_known(self.port, new_id, self.protocol) != self.model.number or \
                ping_known(self.port, self.id, self.protocol) is not None:
            return False
        self.id = new_id
        return True

    def set_baud(self, bps: int) -> None:
        """Move the servo to `bps`: it answers at the new rate from its next packet on, so no
        reply is awaited (the two axes of a 2XL430 share one)."""
        self.port.write(self.id, self.protocol, self.model.role("baud").addr, 1, self.model.baud_codes[bps])

    def write_code(self, name: str, value: int) -> bool:
        """One item written as it is, confirmed by the reply (no checks: the driver's own
        steps, e.g. a baud code put back after a reset)."""
        it = self.item(name)
        return self.port.write(self.id, self.protocol, it.addr, it.size, value)

    def reboot(self) -> bool:
        """Protocol 2.0 reboot (clears a hardware error); True when acknowledged."""
        return self.port.reboot(self.id)

    def factory_reset(self, option: int = 0xFF) -> bool:
        """The servo's factory reset (2.0 `option`: 0xFF everything, 0x01 all but the ID,
        0x02 all but the ID and baud; 1.0 resets everything)."""
        return self.port.factory_reset(self.id, self.protocol, option)

    def answers_as_board_says(self) -> bool:
        from polypod.hal.dynamixel_scan import ping_known
        return ping_known(self.port, self.id, self.protocol) == self.model.number

    # ---- angles
    def limit_names(self) -> str:
        return f"{self.model.role('min_limit').name}, {self.model.role('max_limit').name}"

    def angle_limits(self) -> tuple[int, int]:
        lo_it, hi_it = self.model.role("min_limit"), self.model.role("max_limit")
        v = self.read_items([lo_it, hi_it])
        lo, hi = v[lo_it.name], v[hi_it.name]
        if self.protocol == 1 and lo == hi == 0:
            raise ServoError(f"{self.where()} is in wheel mode (both angle limits 0): it takes no position")
        return lo, hi

    def deg(self, ticks: int) -> float:
        """Degrees from the servo's centre: the one convention of this command."""
        return (ticks - self.model.centre_ticks) / self.model.ticks_per_deg

    def angle(self, ticks: int) -> str:
        return f"{ticks} ticks = {self.deg(ticks):+.1f} deg from the centre"

    def joint_ticks(self) -> tuple[int, int]:
        """The board joint's limits as this servo's ticks (what `calibrate setup` writes)."""
        a, b = joint_to_ticks(self.joint, self.joint.min_rad)[0], joint_to_ticks(self.joint, self.joint.max_rad)[0]
        return min(a, b), max(a, b)

    def joint_limits(self) -> str:
        j, (lo, hi) = self.joint, self.joint_ticks()
        return (f"{j.name}'s joint limits in {self.board_path} "
                f"({math.degrees(j.min_rad):g}..{math.degrees(j.max_rad):g} deg joint angle = {lo}..{hi} ticks = "
                f"{self.deg(lo):+.1f}..{self.deg(hi):+.1f} deg from the centre)")

    # ---- what a value means
    def meaning(self, it, value: int | None) -> str:
        """A value in its units (angles about the centre), or what a code stands for."""
        if value is None:
            return "unknown (no reply)"
        if it.position:
            return f"{self.deg(value):+.1f} deg from the centre"
        named = {"baud_rate": lambda v: baud_text(self.model, v),
                 "operating_mode": lambda v: self.model.operating_modes.get(v, ""),
                 "status_return_level": lambda v: STATUS_RETURN_LEVELS.get(v, ""),
                 "torque_enable": lambda v: "on" if v else "off", "led": lambda v: "on" if v else "off",
                 "drive_mode": lambda v: "reverse" if v & 1 else "normal",
                 "protocol_type": lambda v: f"Protocol {v}.0" if v in (1, 2) else ""}
        bits = {"alarm_led": AX_STATUS_BIT_NAMES, "hardware_error_status": XL_ERROR_NAMES,
                "shutdown": AX_STATUS_BIT_NAMES if self.protocol == 1 else XL_ERROR_NAMES}
        if it.name in named:
            return named[it.name](value)
        if value == 0 and it.name in ("moving_speed", "profile_velocity", "profile_acceleration"):
            return "no limit"                       # 0: the servo's full speed, no profile

        if it.name in bits:
            return ", ".join(n for bit, n in bits[it.name] if value & bit) or "none"
        scale, unit = unit_of(it)
        return f"{value * scale:g} {unit}" if unit else ""

    def shown(self, it, value: int | None) -> str:
        """`value (meaning)`, or for an angle `N ticks = X deg from the centre`."""
        if value is not None and it.position:
            return self.angle(value)
        text = self.meaning(it, value)
        return "unknown (no reply)" if value is None else f"{value} ({text})" if text else str(value)


def unit_of(it) -> tuple[float, str]:
    """(what one count is worth, in which unit): "0.1 V" -> (0.1, "V"), "deg C" -> (1, "deg C")."""
    head, _, rest = it.unit.partition(" ")
    try:
        return float(head), rest
    except ValueError:
        return 1.0, it.unit


def decode(it, raw: int) -> int:
    """A register's value: two's complement where signed, sign and magnitude where the
    catalogue names the direction bit (AX-12A speed and load)."""
    if it.signed and raw >= 1 << (8 * it.size - 1):
        return raw - (1 << (8 * it.size))
    if it.sign_bit is not None and raw & (1 << it.sign_bit):
        return -(raw & ((1 << it.sign_bit) - 1))
    return raw


def refusal(protocol: int, error: int) -> str:
    return refusal_text(protocol, error)


def _without_offset(joint):
    from dataclasses import replace
    return replace(joint, offset_rad=0.0)


def baud_text(model, code: int) -> str:
    for bps, c in model.baud_codes.items():
        if c == code:
            return f"{bps} bps"
    return f"code {code}, no rate dynamixel-sdk sets"
