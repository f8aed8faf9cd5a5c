"""`polypod servo`: one Dynamixel servo, as Dynamixel Wizard offers it.

    ping                    model, protocol, baud
    info                    model, firmware, ID, baud, limits, position, health
    read ITEM               one control-table item by name (e.g. present_voltage)
    write ITEM VALUE        one item, checked against the servo's table first
    move --deg X            to X degrees from the centre, at most --speed-deg-s
    torque on|off
    reboot                  Protocol 2.0 (clears a hardware error)
    factory-reset           asks first; keeps the ID and baud unless --all

Every action takes --port, --id, --baud and --protocol (default: whichever answers,
2.0 first). The names, addresses, ranges and memory areas come from the servo
catalogue (`polypod.boards.servos`); what the servo's table forbids is refused
before anything is sent, in one line with the reason.
"""
from __future__ import annotations

import time

from polypod.cli.calibrate import Prompt, _id_type, _latency

DEFAULT_SPEED_DEG_S = 30.0
# One servo, by hand: a reply that does not come costs this wait, one that comes costs
# nothing, so be generous (a loaded machine or an emulator can answer late).
REPLY_WAIT_MS = 50.0
XL_OPERATING_MODES = {1: "velocity", 3: "position", 4: "extended position", 16: "PWM"}
XL_ERRORS = {1: "result fail", 2: "instruction error", 3: "CRC error", 4: "data range error", 5: "data length error",
             6: "data limit error", 7: "access error"}
AX_ERRORS = ((0x02, "angle limit error"), (0x08, "range error"), (0x40, "instruction error"), (0x20, "overload"),
             (0x04, "overheat"), (0x01, "input voltage error"))


class ServoError(ValueError):
    """One line naming the servo and the reason (polypod.cli prints it, exit 2)."""


class Servo:
    """One servo on an open port: its ID, protocol, catalogue model and control table."""

    def __init__(self, port, dxl_id: int, protocol: int, model, table: dict):
        self.port, self.id, self.protocol, self.model, self.table = port, dxl_id, protocol, model, table

    def where(self) -> str:
        return f"ID {self.id} ({self.model.product}, protocol {self.protocol}.0, {self.port.baud} bps)"

    def item(self, name: str):
        key = name.strip().lower().replace(" ", "_").replace("-", "_")
        if key not in self.table:
            raise ServoError(f"{self.model.product} has no item {name!r}; its items: {', '.join(self.table)}")
        return self.table[key]

    def read(self, name: str) -> int:
        it = self.item(name)
        for _ in range(3):
            value = self.port.read(self.id, self.protocol, it.addr, it.size)
            if value is not None:
                break
            self.port.settle()                  # a late reply must not answer the next read
        else:
            raise ServoError(f"{self.where()} did not answer the read of {it.name}: check its cable and power")
        if it.signed and value >= 1 << (8 * it.size - 1):
            value -= 1 << (8 * it.size)
        return value

    def write(self, name: str, value: int) -> None:
        """Write after the checks the servo's table asks for; ServoError with the reason."""
        it = self.item(name)
        if not it.writable:
            raise ServoError(f"{it.name} of the {self.model.product} is read-only")
        if not it.lo <= value <= it.hi:
            raise ServoError(f"{it.name} of the {self.model.product} takes {it.lo}..{it.hi}, not {value}")
        if it.name == "id":
            raise ServoError("a new ID goes through polypod calibrate set-id, which checks that no other servo "
                             "has it")
        if it.name == "operating_mode" and value not in XL_OPERATING_MODES:
            raise ServoError(f"operating_mode takes " + ", ".join(f"{k} ({v})" for k, v in XL_OPERATING_MODES.items())
                             + f", not {value}")
        if it.name == "baud_rate" and value not in self.model.baud_codes.values():
            raise ServoError(f"baud_rate code {value} is not one dynamixel-sdk can talk at; codes: "
                             + ", ".join(f"{c} ({b} bps)" for b, c in sorted(self.model.baud_codes.items())))
        if it.eeprom and self.protocol == 2 and self.read("torque_enable"):
            raise ServoError(f"{it.name} is in EEPROM, which the {self.model.product} takes only with torque off: "
                             f"polypod servo torque off --id {self.id} first")
        if it.name == "goal_position":
            lo, hi = self.angle_limits()
            if not lo <= value <= hi:
                raise ServoError(f"goal_position {value} is outside the servo's own angle limits {lo}..{hi} "
                                 f"({self.limit_names()})")
        error = self.port.write_status(self.id, self.protocol, it.addr, it.size, value & ((1 << 8 * it.size) - 1))
        if error is None:
            raise ServoError(f"{self.where()} did not answer the write of {it.name}: check its cable and power")
        refused = self.error_text(error)
        if refused:
            raise ServoError(f"{self.where()} refused {it.name} = {value}: {refused}")

    def error_text(self, error: int) -> str:
        if self.protocol == 2:
            return XL_ERRORS.get(error & 0x7F, f"error {error & 0x7F}" if error & 0x7F else "")
        return ", ".join(n for bit, n in AX_ERRORS if error & bit and bit in (0x02, 0x08, 0x40))

    def limit_names(self) -> str:
        return "cw_angle_limit, ccw_angle_limit" if self.protocol == 1 and self.model.name == "ax12a" \
            else "min_position_limit, max_position_limit"

    def angle_limits(self) -> tuple[int, int]:
        if self.model.name == "ax12a":
            lo, hi = self.read("cw_angle_limit"), self.read("ccw_angle_limit")
            if lo == hi == 0:
                raise ServoError(f"{self.where()} is in wheel mode (both angle limits 0): it takes no position")
            return lo, hi
        return self.read("min_position_limit"), self.read("max_position_limit")

    def deg(self, ticks: int) -> float:
        return (ticks - self.model.centre_ticks) / self.model.ticks_per_deg


def _baud_of(servo: Servo, code: int) -> str:
    for bps, c in servo.model.baud_codes.items():
        if c == code:
            return f"{bps} bps"
    return f"code {code}"


def connect(args) -> Servo:
    from polypod.boards.servos import CONTROL_TABLES, MODEL_BY_NUMBER, MODELS, product
    from polypod.hal.dynamixel_port import open_port
    latency = _latency(args.port, 1.0)
    port = open_port(args.port, args.baud, latency)
    try:
        port.port.clearPort()                   # nothing left over from whoever had the port before
        port.set_timeout_ms(REPLY_WAIT_MS + latency)
        number = None
        for protocol in [args.protocol] if args.protocol else [2, 1]:
            for _ in range(2):
                number = port.ping(args.id, protocol)
                if number is not None:
                    break
                port.settle()                   # a late reply must not answer the next request
            if number is not None:
                break
        else:
            tried = f"protocol {args.protocol}.0" if args.protocol else "protocol 2.0 or 1.0"
            raise ServoError(f"no servo answers to ID {args.id} on {args.port} at {args.baud} bps ({tried}): "
                             f"polypod calibrate scan --port {args.port} lists what answers where")
        name = MODEL_BY_NUMBER.get(number)
        if name is None:
            raise ServoError(f"ID {args.id} is a {product(number)}, which polypod does not know (AX-12A, XL430-W250, "
                             "2XL430-W250): use Dynamixel Wizard")
        return Servo(port, args.id, protocol, MODELS[name], CONTROL_TABLES[name])
    except BaseException:
        port.close()
        raise


def _with_servo(action):
    def run(args) -> int:
        servo = connect(args)
        try:
            return action(servo, args)
        finally:
            servo.port.close()
    return run


# ---------------------------------------------------------------- actions
def ping_cmd(servo: Servo, args) -> int:
    print(f"{servo.where()} answers")
    return 0


def info_cmd(servo: Servo, args) -> int:
    from polypod.hal.dynamixel_table import error_names
    r = servo.read
    m = servo.model
    lo, hi = (r("cw_angle_limit"), r("ccw_angle_limit")) if m.name == "ax12a" else \
        (r("min_position_limit"), r("max_position_limit"))
    volt_name = "present_voltage" if m.name == "ax12a" else "present_input_voltage"
    status = servo.port.last_error or 0
    hw = r("hardware_error_status") if m.protocol == 2 else 0
    errors = error_names(m.protocol, status, hw)
    position = r("present_position")
    rows = [("model", f"{m.product} (model {r('model_number')}), firmware {r('firmware_version')}"),
            ("id", f"{servo.id}"),
            ("baud", f"{_baud_of(servo, r('baud_rate'))} (register {r('baud_rate')}), protocol {servo.protocol}.0"),
            ("return delay", f"{2 * r('return_delay_time')} us"),
            ("angle limits", f"{lo}..{hi} ticks = {servo.deg(lo):+.1f}..{servo.deg(hi):+.1f} deg from the centre"
             + ("" if lo or hi else " (wheel mode)")),
            ("position", f"{position} ticks = {servo.deg(position):+.1f} deg, torque "
                         f"{'on' if r('torque_enable') else 'off'}"),
            ("voltage", f"{r(volt_name) / 10:.1f} V (limits {r('min_voltage_limit') / 10:.1f}.."
                        f"{r('max_voltage_limit') / 10:.1f} V)"),
            ("temperature", f"{r('present_temperature')} C (limit {r('temperature_limit')} C)"),
            ("health", ", ".join(errors) if errors else "no error")]
    if m.protocol == 2:
        rows.insert(4, ("operating mode", XL_OPERATING_MODES.get(r("operating_mode"), str(r("operating_mode")))))
    for k, v in rows:
        print(f"{k:<15}{v}")
    return 1 if errors else 0


def _shown(item, value: int) -> str:
    head, _, rest = item.unit.partition(" ")
    try:
        return f" ({value * float(head):g} {rest})"
    except ValueError:
        return f" {item.unit}" if item.unit else ""


def read_cmd(servo: Servo, args) -> int:
    it = servo.item(args.item)
    value = servo.read(it.name)
    print(f"{it.name} = {value}{_shown(it, value)}")
    return 0


def write_cmd(servo: Servo, args) -> int:
    it = servo.item(args.item)
    try:
        value = int(args.value, 0)
    except ValueError:
        raise ServoError(f"{args.value!r} is not a whole number for {it.name}") from None
    servo.write(it.name, value)
    note = ""
    if it.name == "baud_rate":
        note = f": the servo now talks at {_baud_of(servo, value)}, pass --baud to reach it"
    print(f"{it.name} = {value}{_shown(it, value)} written to {servo.where()}{note}")
    return 0


def move_cmd(servo: Servo, args) -> int:
    from polypod.boards.servos import SPEED_UNIT_DEG_S
    m = servo.model
    if abs(args.deg) > m.range_deg:
        raise ServoError(f"--deg {args.deg:g}: the {m.product} turns {m.range_deg:g} deg either way of its centre")
    if not 0 < args.speed_deg_s <= m.speed_deg_s:
        raise ServoError(f"--speed-deg-s {args.speed_deg_s:g}: use more than 0 and at most the "
                         f"{m.product}'s no-load {m.speed_deg_s:g} deg/s")
    if m.protocol == 2 and servo.read("operating_mode") != 3:
        raise ServoError(f"{servo.where()} is not in position mode (operating_mode 3): "
                         f"polypod servo write operating_mode 3 --id {servo.id}, with torque off")
    goal = round(m.centre_ticks + args.deg * m.ticks_per_deg)
    lo, hi = servo.angle_limits()
    if not lo <= goal <= hi:
        raise ServoError(f"--deg {args.deg:g} is {goal} ticks, outside the servo's own angle limits {lo}..{hi} "
                         f"({servo.deg(lo):+.1f}..{servo.deg(hi):+.1f} deg; {servo.limit_names()})")
    unit = SPEED_UNIT_DEG_S[m.name]
    speed = max(1, round(args.speed_deg_s / unit))          # 0 would mean no limit at all
    servo.write("moving_speed" if m.name == "ax12a" else "profile_velocity", speed)
    servo.write("torque_enable", 1)
    start = servo.read("present_position")
    servo.write("goal_position", goal)
    if args.no_wait:
        print(f"{servo.where()}: moving to {args.deg:+.1f} deg ({goal} ticks) at most {speed * unit:.1f} deg/s")
        return 0
    deadline = time.monotonic() + abs(goal - start) / m.ticks_per_deg / (speed * unit) + 2.0
    now = start
    while time.monotonic() < deadline:
        now = servo.read("present_position")
        if abs(now - goal) <= 1:
            break
        time.sleep(0.02)
    print(f"{servo.where()}: at {servo.deg(now):+.1f} deg ({now} ticks; goal {args.deg:+.1f} deg, at most "
          f"{speed * unit:.1f} deg/s), torque on")
    return 0 if abs(now - goal) <= 1 else 1


def torque_cmd(servo: Servo, args) -> int:
    servo.write("torque_enable", 1 if args.state == "on" else 0)
    print(f"{servo.where()}: torque {args.state}")
    return 0


def reboot_cmd(servo: Servo, args) -> int:
    from polypod.hal.dynamixel_scan import ping_known
    if servo.protocol == 1:
        raise ServoError(f"{servo.where()}: Protocol 1.0 has no reboot instruction; power-cycle the servo")
    if not servo.port.reboot(servo.id):
        raise ServoError(f"{servo.where()} did not acknowledge the reboot")
    time.sleep(0.5)                                          # the e-manual's boot time
    if ping_known(servo.port, servo.id, 2) is None:
        raise ServoError(f"{servo.where()} does not answer after the reboot: power-cycle it")
    print(f"{servo.where()}: rebooted, torque off, hardware error cleared")
    return 0


def factory_reset_cmd(servo: Servo, args) -> int:
    from polypod.hal.dynamixel_scan import ping_known
    m, port = servo.model, servo.port
    baud, code = port.baud, servo.read("baud_rate")
    keeps = "every setting" if args.all else f"every setting but its ID {servo.id} and {baud} bps"
    if not Prompt(args.yes).confirm(f"Factory-reset {servo.where()}: {keeps} goes back to the factory's?"):
        print("nothing changed")
        return 1
    factory_baud = 1                                         # AX-12A: code 1 = 1 Mbps; XL430: code 1 = 57600
    factory_bps = next(b for b, c in m.baud_codes.items() if c == factory_baud)
    if servo.protocol == 1 and not args.all and servo.id != 1:
        # 1.0 resets the ID too: ID 1 at the factory rate must be free to put ours back
        port.set_baud(factory_bps)
        taken = ping_known(port, 1, 1) is not None
        port.set_baud(baud)
        if taken:
            raise ServoError(f"a servo already answers as ID 1 at {factory_bps} bps, where the reset would put "
                             f"{servo.where()}: reset it alone on the bus, or with --all")
    option = 0xFF if args.all else 0x02
    if not port.factory_reset(servo.id, servo.protocol, option):
        raise ServoError(f"{servo.where()} did not acknowledge the factory reset")
    time.sleep(0.5)
    if args.all or servo.protocol == 2:
        where = (f"ID 1 at {factory_bps} bps" if args.all else f"ID {servo.id} at {baud} bps")
        print(f"{m.product}: factory settings, now {where}")
        return 0
    # Protocol 1.0 reset everything: put the ID and the baud back, the baud last
    port.set_baud(factory_bps)
    ok = ping_known(port, 1, 1) is not None
    if ok:   # the reply comes from the new ID, which the SDK does not take: confirmed by a ping
        port.write(1, 1, m.id_addr, 1, servo.id)
    ok = ok and ping_known(port, servo.id, 1) is not None
    ok = ok and (code == factory_baud or port.write(servo.id, 1, m.baud_addr, 1, code))
    port.set_baud(baud)
    if not ok or ping_known(port, servo.id, 1) is None:
        raise ServoError(f"the {m.product} was reset but its ID and baud could not be put back: it is at ID 1, "
                         f"{factory_bps} bps (polypod calibrate scan --port {args.port})")
    print(f"{m.product}: factory settings, kept ID {servo.id} at {baud} bps")
    return 0


# ---------------------------------------------------------------- CLI
def _common(p) -> None:
    p.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0 (or polypod emulate's)")
    p.add_argument("--id", type=_id_type, default=1, help="the servo's ID (default 1, the factory's)")
    p.add_argument("--baud", type=int, default=1_000_000, help="baud rate (default 1000000)")
    p.add_argument("--protocol", type=int, choices=(1, 2), default=None,
                   help="1 (AX-12A) or 2 (XL430); default: whichever answers, 2.0 first")


def register(sub) -> None:
    p = sub.add_parser("servo", help="one servo: ping, info, read or write an item, move, torque, reboot, reset",
                       description="One Dynamixel servo (AX-12A, XL430-W250, 2XL430-W250) as Dynamixel Wizard "
                                   "offers it: each action refuses what the servo's control table forbids, in one "
                                   "line with the reason.")
    actions = p.add_subparsers(dest="servo_command", metavar="ACTION")
    actions.required = True

    def action(name, fn, help_text):
        a = actions.add_parser(name, help=help_text)
        _common(a)
        a.set_defaults(func=_with_servo(fn))
        return a
    action("ping", ping_cmd, "does it answer: model, protocol, baud")
    action("info", info_cmd, "model, firmware, baud, limits, position and health (exit 1 on a hardware error)")
    a = action("read", read_cmd, "read one control-table item by name")
    a.add_argument("item", help="the item's name, e.g. present_voltage or 'Goal Position'")
    a = action("write", write_cmd, "write one control-table item by name, checked against the table first")
    a.add_argument("item", help="the item's name, e.g. led")
    a.add_argument("value", help="a whole number in the item's range (0x.. for hex)")
    a = action("move", move_cmd, "move to an angle from the centre with a speed limit (torque on)")
    a.add_argument("--deg", type=float, required=True, help="degrees from the servo's centre, + counter-clockwise")
    a.add_argument("--speed-deg-s", type=float, default=DEFAULT_SPEED_DEG_S,
                   help=f"speed limit in deg/s (default {DEFAULT_SPEED_DEG_S:g})")
    a.add_argument("--no-wait", action="store_true", help="do not wait until it gets there")
    a = action("torque", torque_cmd, "torque on or off")
    a.add_argument("state", choices=("on", "off"), help="on holds the position, off lets it turn by hand")
    action("reboot", reboot_cmd, "reboot a Protocol 2.0 servo (clears its hardware error)")
    a = action("factory-reset", factory_reset_cmd, "factory settings, keeping the ID and baud unless --all")
    a.add_argument("--all", action="store_true", help="reset the ID (to 1) and the baud rate too")
    a.add_argument("--yes", action="store_true", help="do not ask for confirmation")
