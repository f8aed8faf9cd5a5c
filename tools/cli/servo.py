"""`polypod servo`: one Dynamixel servo, as Dynamixel Wizard offers it.

    ping                    model, protocol, baud
    info                    model, firmware, ID, baud, limits, position, health
    dump                    the whole control table: every item, raw and in its units
    read ITEM               one control-table item by name (e.g. present_voltage)
    write ITEM VALUE        one item, checked against the servo's table (and --board) first;
                            EEPROM items and the status return level shown old -> new and confirmed
    move --deg X            to X degrees from the centre, at most --speed-deg-s
    torque on|off
    watch                   position, speed, load, voltage, temperature of one or more servos
    reboot                  Protocol 2.0 (clears a hardware error)
    factory-reset           asks first; keeps the ID and baud unless --all
    find-port               which serial port is the servos' adapter (unplug it and see)

Angles, in and out, are one convention: degrees from the servo's centre (its neutral:
512 ticks on an AX-12A, 2048 on an XL430), + counter-clockwise, with the raw ticks
beside them. Every action takes --port (default: the --board's bus, else every serial
port is tried), --id, --baud and --protocol (default: whichever answers, 2.0 first).
The names, addresses, ranges and memory areas come from the servo catalogue
(`polypod.boards.servos`); what the servo's table forbids is refused before anything
is sent, in one line with the reason; with --board, so are angle limits and moves
beyond the joint's limits in the board (unless --force). The table itself, item by
item, and its maintenance verbs are the driver's `hal.dynamixel_servo.Servo`; here
are the connection and the actions.
"""
from __future__ import annotations

import sys
import time

from polypod.cli import calibrate
from polypod.cli.calibrate import SERVO_BAUDS, Prompt, _id_type, _latency
from polypod.cli.common import add_json_option, number, print_json
from polypod.hal.dynamixel_servo import LIMIT_ITEMS, Servo, ServoError, baud_text, decode, unit_of

DEFAULT_SPEED_DEG_S = 30.0
DEFAULT_BAUD = 1_000_000
# One servo, by hand: a reply that does not come costs this wait, one that comes costs
# nothing, so be generous (a loaded machine or an emulator can answer late).
REPLY_WAIT_MS = 50.0
# written by hand only after the old and new values were shown and confirmed: the
# EEPROM items (kept at power-off) and the one RAM item that silences the servo
CONFIRMED_RAM_ITEMS = ("status_return_level",)
# what `watch` reads, per protocol: (column, item)
WATCHED = {1: (("speed_rpm", "present_speed"), ("load_pct", "present_load"), ("voltage_v", "present_voltage"),
               ("temperature_c", "present_temperature")),
           2: (("speed_rpm", "present_velocity"), ("load_pct", "present_load"),
               ("voltage_v", "present_input_voltage"), ("temperature_c", "present_temperature"))}


# ---------------------------------------------------------------- connecting
def _board_joint(args, dxl_id: int):
    """(board, joint with `dxl_id`) or (None, None) without --board."""
    if not args.board:
        return None, None
    from polypod import boards
    board = boards.load_board(args.board)
    joints = [j for j in board.joints if j.id == dxl_id]
    if args.port and len(joints) > 1:
        import os
        joints = [j for j in joints if os.path.realpath(board.bus(j.bus).device) == os.path.realpath(args.port)]
    if not joints:
        raise ServoError(f"--id {dxl_id} is no joint of {board.path}; its IDs: "
                         + ", ".join(str(j.id) for j in board.joints))
    if len(joints) > 1:
        raise ServoError(f"--id {dxl_id} is " + " and ".join(f"{j.name} (bus {j.bus})" for j in joints)
                         + f" in {board.path}: give --port to say which bus")
    return board, joints[0]


def _protocols(args) -> list[int]:
    return [args.protocol] if args.protocol else [2, 1]


def _open(device: str, baud: int):
    from polypod.hal.dynamixel_port import open_port
    latency = _latency(device, 1.0)
    port = open_port(device, baud, latency)
    port.port.clearPort()                       # nothing left over from whoever had the port before
    port.set_timeout_ms(REPLY_WAIT_MS + latency)
    return port


def _ping(port, dxl_id: int, protocols) -> tuple[int | None, int | None]:
    """(model number, protocol) of the first protocol it answers in."""
    for protocol in protocols:
        number = port.ping(dxl_id, protocol, retries=1)
        if number is not None:
            return number, protocol
    return None, None


def _find_port(dxl_id: int, baud: int, protocols) -> str:
    """The one serial port where `dxl_id` answers at `baud`: every port is tried."""
    from polypod.hal.interfaces import HalConfigError
    ports, hits = calibrate._every_port(), []
    for device in ports:
        try:
            port = _open(device, baud)
        except HalConfigError:
            continue                            # busy or not ours: not the one to use
        try:
            if _ping(port, dxl_id, protocols)[0] is not None:
                hits.append(device)
        finally:
            port.close()
    if len(hits) != 1:
        raise ServoError(f"ID {dxl_id} answers at {baud} bps on " + (" and on ".join(hits) if hits else
                         f"none of {', '.join(ports)}") + ": give --port (polypod servo find-port tells which port "
                         "is the adapter)")
    return hits[0]


def open_bus(args, dxl_id: int):
    """(port, board, joint) for the servo `dxl_id`: --port, else the board's bus, else
    the one serial port where it answers."""
    board, joint = _board_joint(args, dxl_id)
    bus = board.bus(joint.bus) if joint else None
    baud = args.baud or (bus.baud if bus else DEFAULT_BAUD)
    device = args.port or (bus.device if bus else None)
    if device is None:
        device = _find_port(dxl_id, baud, _protocols(args))
        print(f"(ID {dxl_id} answers on {device})", file=sys.stderr)
    return _open(device, baud), board, joint


def identify(port, dxl_id: int, args, board=None, joint=None, pings_only_ok: bool = False) -> Servo:
    """The servo at `dxl_id`, by its model number. A 1.0 servo at status return level 0
    answers bare pings but not the model read: refused, with the way back, unless this
    is the way back (`pings_only_ok`), taken as the board's model (or the first 1.0 model)."""
    from polypod.boards.servos import MODELS, by_number, known_products, product
    number, protocol = _ping(port, dxl_id, _protocols(args))
    if number is None and 1 in _protocols(args) and port.answers_ping(dxl_id, 1):
        if not pings_only_ok:
            raise ServoError(f"ID {dxl_id} on {port.device} answers Protocol 1.0 pings but no reads: its status "
                             f"return level is 0; polypod servo write status_return_level 2 --id {dxl_id} --yes "
                             "brings it back")
        fallback = MODELS[joint.model] if joint else next(m for m in MODELS.values() if m.protocol == 1)
        number, protocol = fallback.number, 1
    if number is None:
        tried = f"protocol {args.protocol}.0" if args.protocol else "protocol 2.0 or 1.0"
        raise ServoError(f"no servo answers to ID {dxl_id} on {port.device} at {port.baud} bps ({tried}): "
                         f"polypod calibrate scan --port {port.device} lists what answers where")
    model = by_number(number)
    if model is None:
        raise ServoError(f"ID {dxl_id} is a {product(number)}, which polypod does not know ({known_products()}): "
                         "use Dynamixel Wizard")
    if joint is not None and MODELS[joint.model].number != number:
        raise ServoError(f"ID {dxl_id} is a {product(number)} but {board.path} says {joint.name} is a {joint.model}: "
                         f"fix joints.{joint.name}.model, or check --id")
    return Servo(port, dxl_id, model, joint, str(board.path) if board else "", protocol)


def connect(args) -> Servo:
    port, board, joint = open_bus(args, args.id)
    way_back = args.servo_command == "write" and args.item.strip().lower().replace(" ", "_") == "status_return_level"
    try:
        return identify(port, args.id, args, board, joint, pings_only_ok=way_back)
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
    m = servo.model
    roles = ["model_number", "baud", "return_delay", "torque_enable", "present", "temperature", "voltage",
             "min_limit", "max_limit"] + (["operating_mode", "hardware_error"] if m.protocol == 2 else [])
    items = [m.role(k) for k in roles] + [m.item(n) for n in ("firmware_version", "temperature_limit",
                                                             "min_voltage_limit", "max_voltage_limit")]
    eeprom = servo.read_items([it for it in items if it.eeprom])
    ram = servo.read_items([it for it in items if not it.eeprom])
    status = servo.port.last_error or 0                  # a 1.0 servo's error bits ride on every reply
    values = {**eeprom, **ram}
    r = values.__getitem__

    def role(k):
        return values[m.role(k).name]
    lo, hi = role("min_limit"), role("max_limit")
    errors = error_names(m.protocol, status, role("hardware_error") if m.protocol == 2 else 0)
    volt = role("voltage")
    rows = [("model", f"{m.product} (model {r('model_number')}), firmware {r('firmware_version')}"),
            ("id", f"{servo.id}"),
            ("baud", f"{baud_text(m, r('baud_rate'))} (register {r('baud_rate')}), protocol {servo.protocol}.0"),
            ("return delay", f"{2 * r('return_delay_time')} us"),
            ("angle limits", f"{lo}..{hi} ticks = {servo.deg(lo):+.1f}..{servo.deg(hi):+.1f} deg from the centre"
             + ("" if lo or hi else " (wheel mode)")),
            ("position", f"{servo.angle(role('present'))}, torque {'on' if r('torque_enable') else 'off'}"),
            ("voltage", f"{volt / 10:.1f} V (limits {r('min_voltage_limit') / 10:.1f}.."
                        f"{r('max_voltage_limit') / 10:.1f} V)"),
            ("temperature", f"{r('present_temperature')} C (limit {r('temperature_limit')} C)"),
            ("health", ", ".join(errors) if errors else "no error")]
    if m.protocol == 2:
        rows.insert(4, ("operating mode", m.operating_modes.get(r("operating_mode"), str(r("operating_mode")))))
    if servo.joint is not None:
        rows.append(("board", servo.joint_limits()))
    if args.json:
        print_json({"id": servo.id, "model": m.product, "model_number": r("model_number"),
                    "firmware": r("firmware_version"), "protocol": servo.protocol, "baud": r("baud_rate"),
                    "baud_bps": next((bps for bps, c in m.baud_codes.items() if c == r("baud_rate")), None),
                    "return_delay_us": 2 * r("return_delay_time"),
                    "operating_mode": m.operating_modes.get(r("operating_mode"), r("operating_mode"))
                    if m.protocol == 2 else None,
                    "limits_ticks": [lo, hi], "limits_deg": [servo.deg(lo), servo.deg(hi)],
                    "present_ticks": role("present"), "present_deg": servo.deg(role("present")),
                    "torque_on": bool(r("torque_enable")), "voltage_v": volt / 10,
                    "voltage_limits_v": [r("min_voltage_limit") / 10, r("max_voltage_limit") / 10],
                    "temperature_c": r("present_temperature"), "temperature_limit_c": r("temperature_limit"),
                    "errors": list(errors), "joint": servo.joint.name if servo.joint is not None else None})
        return 1 if errors else 0
    for k, v in rows:
        print(f"{k:<15}{v}")
    return 1 if errors else 0


def dump_cmd(servo: Servo, args) -> int:
    """Every item of the control table: EEPROM by one read, RAM by another; an item the
    catalogue knows the factory value of says it where it differs, as Dynamixel Wizard does."""
    raw = {}
    for area in (True, False):
        items = [it for it in servo.table.values() if it.eeprom == area]
        raw.update(zip((it.name for it in items), servo.read_raw(items)))
    factory = servo.model.defaults
    if args.json:
        items = []
        for it in servo.table.values():
            value = decode(it, raw[it.name])
            items.append({"addr": it.addr, "item": it.name, "area": "EEPROM" if it.eeprom else "RAM",
                          "access": "RW" if it.writable else "R", "raw": raw[it.name], "value": value,
                          "meaning": servo.meaning(it, value), "factory": factory.get(it.name)})
        print_json({"id": servo.id, "model": servo.model.product, "protocol": servo.protocol, "items": items})
        return 0
    print(f"{servo.where()}: control table")
    print(f"{'addr':>4}  {'item':<24} {'area':<6} {'access':<6} {'raw':>10}  value")
    for it in servo.table.values():
        value = decode(it, raw[it.name])
        note = f"  [factory {factory[it.name]}]" if it.name in factory and factory[it.name] != value else ""
        print(f"{it.addr:>4}  {it.name:<24} {'EEPROM' if it.eeprom else 'RAM':<6} {'RW' if it.writable else 'R':<6} "
              f"{raw[it.name]:>10}  {servo.meaning(it, value)}{note}".rstrip())
    return 0


def read_cmd(servo: Servo, args) -> int:
    it = servo.item(args.item)
    value = servo.read(it.name)
    if args.json:
        print_json({"id": servo.id, "item": it.name, "addr": it.addr, "value": value, "shown": servo.shown(it, value)})
        return 0
    print(f"{it.name} = {servo.shown(it, value)}")
    return 0


def _consequence(servo: Servo, it, value: int) -> str:
    if it.name == "status_return_level" and value < 2:
        what = "pings only: reads and writes" if value == 0 else "pings and reads only: writes"
        return (f"; it will then answer {what} go unanswered, and polypod run, doctor and calibrate cannot "
                f"configure it. The way back: polypod servo write status_return_level 2 --id {servo.id} --yes, "
                "or polypod calibrate setup")
    if it.name == "baud_rate":
        return f"; it will then talk at {baud_text(servo.model, value)} only (pass --baud to reach it)"
    if it.name in LIMIT_ITEMS and servo.joint is None:
        return "; no --board given: not checked against a joint's limits"
    return ""


def write_cmd(servo: Servo, args) -> int:
    it = servo.item(args.item)
    try:
        value = int(args.value, 0)
    except ValueError:
        raise ServoError(f"{args.value!r} is not a whole number for {it.name}") from None
    servo.check(it.name, value, args.force)
    if it.eeprom or it.name in CONFIRMED_RAM_ITEMS:
        old = servo.try_read(it.name)
        kept = ", kept in EEPROM at power-off" if it.eeprom else ""
        if not Prompt(args.yes).confirm(f"{servo.where()}: {it.name} {servo.shown(it, old)} -> "
                                        f"{servo.shown(it, value)}{kept}{_consequence(servo, it, value)}. Write?"):
            print("nothing written")
            return 1
    servo.write(it.name, value, args.force)
    note = ""
    if it.name == "baud_rate":
        note = f": the servo now talks at {baud_text(servo.model, value)}, pass --baud to reach it"
    elif it.name == "status_return_level" and value < 2:
        note = (f": it now answers {'pings only' if value == 0 else 'pings and reads only'}; to undo: "
                f"polypod servo write status_return_level 2 --id {servo.id} --yes")
    print(f"{it.name} = {servo.shown(it, value)} written to {servo.where()}{note}")
    return 0


def move_cmd(servo: Servo, args) -> int:
    from polypod.boards.servos import POSITION_MODE
    m = servo.model
    if abs(args.deg) > m.range_deg:
        raise ServoError(f"--deg {args.deg:g}: the {m.product} turns {m.range_deg:g} deg either way of its centre")
    if args.speed_deg_s > m.speed_deg_s:
        raise ServoError(f"--speed-deg-s {args.speed_deg_s:g}: use at most the {m.product}'s no-load "
                         f"{m.speed_deg_s:g} deg/s")
    if m.protocol == 2 and servo.read("operating_mode") != POSITION_MODE:
        raise ServoError(f"{servo.where()} is not in position mode (operating_mode {POSITION_MODE}): "
                         f"polypod servo write operating_mode {POSITION_MODE} --id {servo.id}, with torque off")
    goal = round(m.centre_ticks + args.deg * m.ticks_per_deg)
    lo, hi = servo.angle_limits()
    if not lo <= goal <= hi:
        raise ServoError(f"--deg {args.deg:g} is {goal} ticks, outside the servo's own angle limits {lo}..{hi} "
                         f"({servo.deg(lo):+.1f}..{servo.deg(hi):+.1f} deg; {servo.limit_names()})")
    if servo.joint is not None and not args.force:
        jlo, jhi = servo.joint_ticks()
        if not jlo <= goal <= jhi:
            raise ServoError(f"--deg {args.deg:g} ({goal} ticks) is beyond {servo.joint_limits()}; --force moves "
                             "it anyway")
    unit = m.speed_unit_deg_s
    speed = max(1, round(args.speed_deg_s / unit))          # 0 would mean no limit at all
    servo.write(m.role("speed_limit").name, speed)
    servo.write("torque_enable", 1)
    start = servo.present_ticks()
    servo.write("goal_position", goal, args.force)
    if args.no_wait:
        print(f"{servo.where()}: moving to {servo.angle(goal)} at most {speed * unit:.1f} deg/s")
        return 0
    deadline = time.monotonic() + abs(goal - start) / m.ticks_per_deg / (speed * unit) + 2.0
    now = start
    while time.monotonic() < deadline:
        now = servo.present_ticks()
        if abs(now - goal) <= 1:
            break
        time.sleep(0.02)
    print(f"{servo.where()}: at {servo.angle(now)} (goal {args.deg:+.1f} deg, at most {speed * unit:.1f} deg/s), "
          "torque on")
    return 0 if abs(now - goal) <= 1 else 1


def torque_cmd(servo: Servo, args) -> int:
    servo.write("torque_enable", 1 if args.state == "on" else 0)
    print(f"{servo.where()}: torque {args.state}")
    return 0


def reboot_cmd(servo: Servo, args) -> int:
    from polypod.hal.dynamixel_scan import ping_known
    if servo.protocol == 1:
        raise ServoError(f"{servo.where()}: Protocol 1.0 has no reboot instruction; power-cycle the servo")
    if not servo.reboot():
        raise ServoError(f"{servo.where()} did not acknowledge the reboot")
    time.sleep(0.5)                                          # the e-manual's boot time
    if ping_known(servo.port, servo.id, 2) is None:
        raise ServoError(f"{servo.where()} does not answer after the reboot: power-cycle it")
    print(f"{servo.where()}: rebooted, torque off, hardware error cleared")
    return 0


def _others_on_the_bus(servo: Servo) -> list[int]:
    """IDs of the other servos that answer at this baud, in either protocol (each ID asked
    twice: a lost reply must not make the bus look empty)."""
    from polypod.hal.dynamixel_scan import combos, find
    port = servo.port
    found, _ = find(port, combos([port.baud]), [i for i in range(254) if i != servo.id], port.latency_ms,
                    attempts=2)
    port.set_timeout_ms(REPLY_WAIT_MS + port.latency_ms)
    return sorted({f.id for f in found})


def factory_reset_cmd(servo: Servo, args) -> int:
    from polypod.hal.dynamixel_scan import ping_known, taken
    m, port = servo.model, servo.port
    baud, code = port.baud, servo.read("baud_rate")
    factory_baud = m.defaults["baud_rate"]                   # AX: code 1 = 1 Mbps; X series: code 1 = 57600
    factory_bps = next(b for b, c in m.baud_codes.items() if c == factory_baud)
    # where the reset puts it for good (--all) or for a moment (1.0 resets the ID too, ours
    # is then put back): ID 1 at the factory rate, which must be free. Overlapping
    # replies there are two servos, never a free ID.
    if (args.all or servo.protocol == 1) and not (servo.id == 1 and baud == factory_bps):
        port.set_baud(factory_bps)
        try:
            clash = taken(port, 1, m.protocol)
        finally:
            port.set_baud(baud)
        if clash:
            raise ServoError(f"a servo (or two) already answers as ID 1 at {factory_bps} bps, where the reset would "
                             f"put {servo.where()}: reset it alone on the bus"
                             + ("" if args.all else ", or with --all"))
    if args.all and not args.force:
        others = _others_on_the_bus(servo)
        if others:
            raise ServoError(f"{len(others)} other servo{'s' if len(others) > 1 else ''} answer on {port.device} "
                             f"at {baud} bps (ID {', '.join(map(str, others))}): --all makes {servo.where()} ID 1 at "
                             f"{factory_bps} bps, where every servo reset with --all lands: reset it alone on the bus, "
                             "or pass --force")
    keeps = "every setting, its ID (to 1) and baud rate included," if args.all else \
        f"every setting but its ID {servo.id} and {baud} bps"
    if not Prompt(args.yes).confirm(f"Factory-reset {servo.where()}: {keeps} goes back to the factory's?"):
        print("nothing changed")
        return 1
    option = 0xFF if args.all else 0x02
    if not servo.factory_reset(option):
        raise ServoError(f"{servo.where()} did not acknowledge the factory reset")
    time.sleep(0.5)
    if args.all or servo.protocol == 2:
        where = (f"ID 1 at {factory_bps} bps" if args.all else f"ID {servo.id} at {baud} bps")
        print(f"{m.product}: factory settings, now {where}")
        return 0
    # Protocol 1.0 reset everything: put the ID and the baud back, the baud last
    port.set_baud(factory_bps)
    reset = Servo(port, 1, m, protocol=1)
    ok = ping_known(port, 1, 1) is not None and reset.set_id(servo.id)
    ok = ok and (code == factory_baud or reset.write_code("baud_rate", code))
    port.set_baud(baud)
    if not ok or ping_known(port, servo.id, 1) is None:
        raise ServoError(f"the {m.product} was reset but its ID and baud could not be put back: it is at ID 1, "
                         f"{factory_bps} bps (polypod calibrate scan --port {port.device})")
    print(f"{m.product}: factory settings, kept ID {servo.id} at {baud} bps")
    return 0


# ---------------------------------------------------------------- watch
class LivePlot:
    """One matplotlib window: a panel per quantity, a line per servo, redrawn per sample."""

    QUANTITIES = (("position_deg", "position (deg from the centre)"), ("speed_rpm", "speed (rpm)"),
                  ("load_pct", "load (%)"), ("voltage_v", "voltage (V)"), ("temperature_c", "temperature (C)"))
    NON_INTERACTIVE = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")

    def __init__(self, ids: list[int]):
        try:
            import matplotlib.pyplot as plt
        except ImportError:
            from polypod import install_hint
            raise ServoError(f"--plot needs matplotlib: {install_hint('plot')}") from None
        self.plt = plt
        self.shown = plt.get_backend().lower() not in self.NON_INTERACTIVE
        if not self.shown:
            print(f"note: --plot: no window to show it in (matplotlib backend {plt.get_backend()}); the values "
                  "are printed", file=sys.stderr)
        self.fig, axes = plt.subplots(len(self.QUANTITIES), 1, sharex=True, figsize=(8, 9), num="polypod servo watch",
                                      clear=True)
        self.t: list[float] = []
        self.lines = {}
        for ax, (key, label) in zip(axes, self.QUANTITIES):
            ax.set_ylabel(label, fontsize=8)
            for i in ids:
                self.lines[key, i], = ax.plot([], [], label=f"ID {i}")
        axes[0].legend(loc="upper left", fontsize=8)
        axes[-1].set_xlabel("time (s)")
        if self.shown:
            plt.ion()
            plt.show(block=False)

    @property
    def open(self) -> bool:
        return self.plt.fignum_exists(self.fig.number)

    def add(self, t: float, rows: dict) -> None:
        """rows: {id: {quantity: value} or None (no reply: a gap)}."""
        self.t.append(t)
        for (key, i), line in self.lines.items():
            row = rows.get(i)
            line.set_data(self.t, [*line.get_ydata(), float("nan") if row is None else row[key]])
        for ax in self.fig.axes:
            ax.relim()
            ax.autoscale_view()
        self.fig.canvas.draw_idle()

    def wait(self, seconds: float) -> None:
        """Sleep, the window's events served meanwhile (it redraws, resizes, closes)."""
        if self.shown:
            self.plt.pause(seconds)
        else:
            time.sleep(seconds)


def _readout(servo: Servo) -> dict | None:
    """Position, speed, load, voltage and temperature in their units, by one read; None if silent."""
    pairs = WATCHED[servo.protocol]
    try:
        v = servo.read_items([servo.item("present_position"), *(servo.item(n) for _, n in pairs)])
    except ServoError:
        return None
    row = {"position_deg": servo.deg(v["present_position"]), "ticks": v["present_position"]}
    for key, name in pairs:
        row[key] = v[name] * unit_of(servo.item(name))[0]
    return row


def watch_cmd(args) -> int:
    ids = list(dict.fromkeys(args.id or [1]))
    port, board, joint = open_bus(args, ids[0])
    try:
        servos = [identify(port, i, args, *_board_joint(args, i)) for i in ids]
        plot = LivePlot(ids) if args.plot else None
        print(f"{'t_s':>8} {'ID':>3} {'ticks':>6} {'pos_deg':>8} {'speed_rpm':>9} {'load_pct':>8} {'volt_V':>6} "
              f"{'temp_C':>6}")
        t0, n = time.monotonic(), 0
        while not args.samples or n < args.samples:
            t, rows = time.monotonic() - t0, {}
            for s in servos:
                rows[s.id] = r = _readout(s)
                if r is None:
                    print(f"{t:8.2f} {s.id:>3}  no reply")
                else:
                    print(f"{t:8.2f} {s.id:>3} {r['ticks']:>6} {r['position_deg']:>+8.1f} {r['speed_rpm']:>+9.1f} "
                          f"{r['load_pct']:>+8.1f} {r['voltage_v']:>6.1f} {r['temperature_c']:>6.0f}")
            sys.stdout.flush()
            if plot:
                plot.add(t, rows)
                if plot.shown and not plot.open:       # the window closed: done
                    break
            n += 1
            wait = t0 + n / args.rate_hz - time.monotonic()
            if wait > 0 and plot:
                plot.wait(wait)
            elif wait > 0:
                time.sleep(wait)
    except KeyboardInterrupt:                          # Ctrl-C is how a watch ends
        print()
    finally:
        port.close()
    return 0


def find_port_cmd(args) -> int:
    return calibrate.find_port_cmd(args)


# ---------------------------------------------------------------- CLI
def _common(p, many_ids: bool = False) -> None:
    p.add_argument("--port", default=None, help="serial device, e.g. /dev/ttyUSB0 (or polypod emulate's); default: "
                                               "the --board's bus, else every serial port is tried")
    if many_ids:
        p.add_argument("--id", type=_id_type, action="append", default=None, metavar="0..253",
                       help="a servo's ID, 0..253 (repeat for more servos; default 1, the factory's)")
    else:
        p.add_argument("--id", type=_id_type, default=1, metavar="0..253",
                       help="the servo's ID, 0..253 (default 1, the factory's)")
    p.add_argument("--baud", type=int, choices=SERVO_BAUDS, default=None, metavar="BAUD",
                   help="baud rate, one a servo can have: " + ", ".join(map(str, SERVO_BAUDS))
                        + f" (default: the --board's bus, else {DEFAULT_BAUD})")
    p.add_argument("--protocol", type=int, choices=(1, 2), default=None,
                   help="1 (AX-12A) or 2 (XL430); default: whichever answers, 2.0 first")
    p.add_argument("--board", default=None,
                   help="the robot's board (name or .toml file): the servo's port and baud from its bus, and its "
                        "joint's limits guard writes and moves")


def register(sub) -> None:
    p = sub.add_parser("servo", help="one servo: ping, info, dump, read, write, move, torque, watch, reboot, reset",
                       description="One Dynamixel servo (AX-12A, XL430-W250, 2XL430-W250) as Dynamixel Wizard "
                                   "offers it: each action refuses what the servo's control table forbids, in one "
                                   "line with the reason. Angles, in and out: degrees from the servo's centre (its "
                                   "neutral: 512 ticks AX-12A, 2048 XL430), + counter-clockwise, the raw ticks "
                                   "beside them.")
    actions = p.add_subparsers(dest="servo_command", metavar="ACTION")
    actions.required = True

    def action(name, fn, help_text, many_ids=False, servo=True):
        a = actions.add_parser(name, help=help_text)
        _common(a, many_ids)
        a.set_defaults(func=_with_servo(fn) if servo else fn)
        return a

    def yes_force(a, what):
        a.add_argument("--yes", action="store_true", help="do not ask for confirmation")
        a.add_argument("--force", action="store_true", help=what)
    action("ping", ping_cmd, "does it answer: model, protocol, baud")
    a = action("info", info_cmd, "model, firmware, baud, limits, position and health (exit 1 on a hardware error)")
    add_json_option(a, "id, model, firmware, baud, limits, position, voltage, temperature, errors")
    a = action("dump", dump_cmd, "the whole control table: address, item, area, access, raw value and its meaning")
    add_json_option(a, "id, model, protocol, items: addr, item, area, access, raw, value, meaning, factory")
    a = action("read", read_cmd, "read one control-table item by name (angles: ticks and deg from the centre)")
    a.add_argument("item", help="the item's name, e.g. present_voltage or 'Goal Position'")
    add_json_option(a, "id, item, addr, value, shown")
    a = action("write", write_cmd, "write one control-table item by name, checked against the table first; "
                                   "EEPROM items and the status return level are shown old -> new and confirmed")
    a.add_argument("item", help="the item's name, e.g. led")
    a.add_argument("value", help="a whole number in the item's range (0x.. for hex); angles in ticks")
    yes_force(a, "write an angle limit or goal beyond the --board's joint limits anyway")
    a = action("move", move_cmd, "move to an angle from the centre with a speed limit (torque on)")
    a.add_argument("--deg", type=number(-180, 180), required=True,
                   help="degrees from the servo's centre, + counter-clockwise, -180..180 (the AX-12A turns 150 "
                        "either way)")
    a.add_argument("--speed-deg-s", type=number(0, 360, lo_open=True), default=DEFAULT_SPEED_DEG_S,
                   help=f"speed limit in deg/s, more than 0 and at most the servo's no-load speed (AX-12A 354, "
                        f"XL430 342; default {DEFAULT_SPEED_DEG_S:g})")
    a.add_argument("--no-wait", action="store_true", help="do not wait until it gets there")
    a.add_argument("--force", action="store_true", help="move beyond the --board's joint limits anyway")
    a = action("torque", torque_cmd, "torque on or off")
    a.add_argument("state", choices=("on", "off"), help="on holds the position, off lets it turn by hand")
    a = action("watch", watch_cmd, "position, speed, load, voltage and temperature of one or more servos, live",
               many_ids=True, servo=False)
    a.add_argument("--rate-hz", type=number(0.1, 50), default=5.0, help="readings a second, 0.1..50 (default 5)")
    a.add_argument("--samples", type=number(0, 1_000_000, integer=True), default=0,
                   help="stop after this many readings, 0..1000000 (default 0: until Ctrl-C)")
    a.add_argument("--plot", action="store_true", help="also a live plot (matplotlib, the plot extra)")
    action("reboot", reboot_cmd, "reboot a Protocol 2.0 servo (clears its hardware error)")
    a = action("factory-reset", factory_reset_cmd, "factory settings, keeping the ID and baud unless --all")
    a.add_argument("--all", action="store_true", help="reset the ID (to 1) and the baud rate too: one servo on "
                                                      "the bus at a time")
    yes_force(a, "with --all, reset although other servos answer on the bus")
    a = actions.add_parser("find-port", help="which serial port is the servos' adapter: unplug it and see",
                           description="List the serial ports, ask you to unplug the servos' USB adapter, list them "
                                       "again: the port that vanished is the adapter.")
    a.add_argument("--settle-s", type=number(0, 10), default=0.5,
                   help="seconds to wait after Enter for the system to drop the device, 0..10 (default 0.5)")
    a.set_defaults(func=find_port_cmd)
