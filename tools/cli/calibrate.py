"""`polypod calibrate`: find, renumber and set up servos, zero the joints, calibrate the toes.

    scan     every servo on a port (or every port): all baud rates, both protocols
    set-id   renumber one servo (never onto an ID another servo has)
    setup    the board's servo settings, baud rate last
    zero     torque off, neutral pose by hand, record each joint's offset
    range    torque off, each joint by hand to both ends: its limits in the board
    contacts toes lifted, then standing: a threshold per leg
    check    a live view of angles, contacts and servo health

Safe to stop at any point: the servo steps write one register at a time (each
write is whole on the servo, and setup finds servos at any baud when run again),
and results go to the board's calibration file only at the end of a step, by an
atomic replace. Prompts read stdin; confirmations take --yes.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from datetime import datetime

from polypod.boards import MAX_OFFSET_DEG, write_calibration
from polypod.boards.servos import SERVO_BAUDS
from polypod.cli.common import add_board_options, argparse_hidden, load, number
from polypod.hal.dynamixel_scan import (KNOWN_SERVO_WAIT_MS, Found, answer, combos, duplicate_text, duplicates,
                                        find, not_a_bus, patient, pings_only_text, recheck, taken)

# The threshold sits a quarter of the way from the standing reading to the lifted
# one, as the paper's 50 counts do between "grounded < 5" and "suspended > 200": a
# toe only brushing the ground reads in between and should not count as contact.
THRESHOLD_FRACTION = 0.25
CONTACT_SAMPLES = 20
CHECK_INTERVAL_S = 0.2


class CalibrationError(ValueError):
    """One line naming what and the fix (polypod.cli prints ValueErrors as one line)."""


# ---------------------------------------------------------------- prompts
class Prompt:
    """Questions on stderr, answers from stdin (tests feed it); --yes answers yes."""

    def __init__(self, yes: bool = False):
        self.yes = yes

    def _ask(self, text: str) -> str | None:
        print(text, end="", file=sys.stderr, flush=True)
        line = sys.stdin.readline()
        return None if line == "" else line.strip()  # "" is end of input

    def confirm(self, question: str) -> bool:
        if self.yes:
            return True
        answer = self._ask(question + " [y/N] ")
        return answer is not None and answer.lower() in ("y", "yes")

    def wait(self, instruction: str) -> bool:
        """False when stdin ends: the user cannot have done it."""
        if self.yes:
            return True
        return self._ask(instruction + " Press Enter (Ctrl-C stops, nothing is written) ") is not None


# ---------------------------------------------------------------- ports
def _progress(stream=None):
    stream = stream or sys.stderr
    tty = stream.isatty()

    def show(text: str, done: bool = False) -> None:
        if tty:  # one line rewritten in place; finished lines stay
            stream.write("\r\x1b[K" + text + ("\n" if done else ""))
        elif done:
            stream.write(text + "\n")
        stream.flush()
    return show


def _open(device: str, baud: int, latency_ms: float, name: str = ""):
    from polypod.hal.dynamixel_port import open_port
    return open_port(device, baud, latency_ms, name)


def _latency(device: str, default_ms: float) -> float:
    """The USB latency timer where the system tells it (a fresh FTDI adapter: 16 ms)."""
    from polypod.hal.dynamixel_port import latency_timer_ms
    lat = latency_timer_ms(device)
    return float(lat) if lat is not None else default_ms


# The USB adapters of Dynamixel buses, by USB vendor and product ID (None: any of the
# vendor's): what a scan or a servo command without --port may open. Any other serial
# port (a modem, a GPS, a UART, another robot's controller) is not polypod's to poke:
# opening one raises its DTR and RTS lines and leaves it at 1 Mbps raw.
ADAPTERS = {(0x0403, 0x6014): "FTDI FT232H (ROBOTIS U2D2)", (0x0403, 0x6001): "FTDI FT232R (USB2Dynamixel)",
            (0x0403, 0x6015): "FTDI FT231X", (0x2F5D, None): "ROBOTIS (OpenRB, OpenCR, U2D2 PHB)"}


def list_ports() -> list[str]:
    """The serial ports the system lists (USB adapters, UARTs), sorted."""
    from serial.tools import list_ports as lp
    return sorted(p.device for p in lp.comports())


def serial_ports() -> list[tuple[str, str]]:
    """(device, which Dynamixel adapter it is, or "" for a port that is none), sorted."""
    from serial.tools import list_ports as lp
    out = []
    for p in lp.comports():
        what = ADAPTERS.get((p.vid, p.pid)) or ADAPTERS.get((p.vid, None)) or ""
        out.append((p.device, what))
    return sorted(out)


def _every_port() -> list[str]:
    """The Dynamixel adapters plugged in (no other serial port is opened without --port)."""
    ports = serial_ports()
    adapters = [d for d, what in ports if what]
    if not adapters:
        others = [d for d, _ in ports]
        raise CalibrationError("no Dynamixel USB adapter found" + (
            f" (serial ports that are none: {', '.join(others)}, not opened: they are not known adapters)" if others
            else "") + ": plug in the adapter (polypod servo find-port tells which it is), or give --port")
    return adapters


def find_port_cmd(args) -> int:
    """LeRobot's way: the port that vanishes when the adapter is unplugged is the adapter."""
    import os
    before = list_ports()
    print("serial ports now: " + (", ".join(before) or "none"))
    if not before:
        print("no serial port at all: plug the USB adapter in first")
        return 1
    # its stable name, while it is still there (ttyUSB numbers change between plug-ins)
    by_id = "/dev/serial/by-id"
    links = {os.path.realpath(os.path.join(by_id, n)): os.path.join(by_id, n)
             for n in (sorted(os.listdir(by_id)) if os.path.isdir(by_id) else [])}
    if not Prompt().wait("Unplug the USB adapter of the servos (the U2D2)."):
        print("stopped: no port found")
        return 1
    time.sleep(args.settle_s)                 # the system takes a moment to drop the device
    after = set(list_ports())
    gone = [p for p in before if p not in after]
    if len(gone) != 1:
        print("no port vanished: was the adapter plugged in, and unplugged?" if not gone else
              "several ports vanished (" + ", ".join(gone) + "): unplug only the servos' adapter and try again")
        return 1
    stable = links.get(os.path.realpath(gone[0]))
    print(f"the adapter is {gone[0]}" + (f" ({stable}, a name that stays the same: use it in the board's "
                                         "buses.NAME.device)" if stable else "") + "; plug it back in")
    return 0


def _id_type(text: str) -> int:
    import argparse
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 253:
        raise argparse.ArgumentTypeError(f"{text!r} is not a servo ID; use 0..253")
    return v


# ---------------------------------------------------------------- scan
def scan_cmd(args) -> int:
    """One port, the board's buses, or every serial port; 1 if anything is amiss."""
    import os
    from polypod.hal.interfaces import HalConfigError
    board = load(args) if args.board else None
    if board is None:
        targets = [(args.port, [])] if args.port else [(p, []) for p in _every_port()]
    else:
        used = [b for b in board.buses if any(j.bus == b.name for j in board.joints)]
        devices = [args.port] if args.port else [b.device for b in used]
        targets = []
        for device in devices:
            mine = {b.name for b in used if os.path.realpath(b.device) == os.path.realpath(device)}
            # a port that is none of the board's buses (the adapter plugged in elsewhere): all its servos
            targets.append((device, [j for j in board.joints if j.bus in mine or not mine]))
    code, ports = 0, []
    for device, expected in targets:
        try:
            port_code, record = _scan_port(args, device, expected, several=len(targets) > 1)
            code = max(code, port_code)
            ports.append(record)
        except HalConfigError as e:
            if args.port or board is not None:
                raise
            print(f"{device}: not scanned: {e}", file=sys.stderr)     # every port: one that will not open
            ports.append({"device": device, "error": str(e)})
    if args.json:
        from polypod.cli.common import print_json
        print_json({"ok": code == 0, "ports": ports})
    return code


def _scan_port(args, device: str, expected: list, several: bool) -> tuple[int, dict]:
    """(exit code, the port's record for --json: device, servos, not_a_bus, duplicate_ids,
    missing); the text lines are printed unless --json."""
    say = (lambda *a, **k: None) if args.json else print
    lat = _latency(device, 1.0)
    if lat > 1.0:
        print(f"note: {device}: USB latency timer is {lat:g} ms, the scan waits that long per ping; "
              "1 ms makes it faster (polypod doctor shows how)", file=sys.stderr)
    pairs = combos(args.baud, tuple(args.protocol) if args.protocol else (1, 2))
    ids = list(range(args.max_id + 1))
    show = _progress()
    port = _open(device, pairs[0][0] if pairs else 1_000_000, lat)
    try:
        found, skipped = find(port, pairs, ids, lat, args.timeout_ms, progress=show)
        # a loaded machine loses replies: once more, patiently, for what did not answer,
        # where servos did (a bus is mostly at one baud), and for the board's IDs everywhere
        answered = [bp for bp in pairs if any((f.baud, f.protocol) == bp for f in found)]
        silent = [i for i in ids if not any(f.id == i for f in found)]
        if answered and silent:
            found += find(port, answered, silent, lat, args.timeout_ms, extra_ms=KNOWN_SERVO_WAIT_MS,
                          progress=lambda text, done=False: show("again: " + text, done))[0]
        lost = [j.id for j in expected if j.id in ids and not any(f.id == j.id for f in found)]
        if lost:
            found += find(port, [bp for bp in pairs if bp not in answered], lost, lat, args.timeout_ms,
                          attempts=2, extra_ms=KNOWN_SERVO_WAIT_MS,
                          progress=lambda text, done=False: show("board IDs: " + text, done))[0]
    finally:
        port.close()
    if skipped:
        print("not scanned (dynamixel-sdk cannot set them): " + ", ".join(f"{b} bps" for b in sorted(set(skipped))),
              file=sys.stderr)
    if several:
        say(f"{device}:")
    bogus = not_a_bus(found, len(ids))
    if bogus:
        say(f"{device}: {bogus}: nothing listed; check that it is the servos' adapter and its wiring")
        return 1, {"device": device, "servos": [], "not_a_bus": bogus, "duplicate_ids": [], "missing": []}
    missing = [j for j in expected if not any(f.id == j.id for f in found)]
    if not found:
        say(f"no servo answered on {device}: check the servos' power (the U2D2 does not supply it), "
            "the cable, and that each servo's LED blinks at power-on")
    else:
        say(f"{'ID':>3}  {'model':<26} {'protocol':<9} {'baud':>8}")
        for f in sorted(found, key=lambda f: (f.id, f.protocol, f.baud)):
            say(f"{f.id:>3}  {f.model:<26} {f.protocol}.0{'':<6} {f.baud:>8}")
    twins = sorted({f.id for f in found if f.duplicate})
    for i in twins:
        say(duplicate_text(i) + "; connect them one at a time and renumber with polypod calibrate set-id")
    dup = {i: fs for i, fs in duplicates(found).items() if i not in twins}
    for i, fs in sorted(dup.items()):
        say(f"ID {i} answers as " + " and as ".join(f.where() for f in fs) + ": two servos have one ID; "
            "connect them one at a time and renumber with polypod calibrate set-id")
    if missing:
        say(f"not found on {device}, of board {args.board}: " + ", ".join(f"{j.name} (ID {j.id})" for j in missing)
            + ": check their cables and power (polypod doctor --board " + args.board + ")")
    record = {"device": device, "not_a_bus": None,
              "servos": [{"id": f.id, "model": f.model, "protocol": f.protocol, "baud": f.baud}
                         for f in sorted(found, key=lambda f: (f.id, f.protocol, f.baud))],
              "duplicate_ids": sorted(set(twins) | set(dup)),
              "missing": [{"joint": j.name, "id": j.id} for j in missing]}
    return (1 if dup or twins or missing or not found else 0), record


# ---------------------------------------------------------------- set-id
def set_id_cmd(args) -> int:
    from polypod.boards.servos import by_number
    from polypod.hal.dynamixel_servo import Servo
    a, b = args.from_id, args.to_id
    if b > 252:
        raise CalibrationError(f"--to {b}: use an ID from 0 to 252 (253 must never be an AX-12A's, 254 is broadcast)")
    if a == b:
        raise CalibrationError(f"--from and --to are both {a}: nothing to do")
    lat = _latency(args.port, 1.0)
    pairs = combos()
    port = _open(args.port, pairs[0][0], lat)
    try:
        # patient, twice: a lost reply must not hide the servo, nor an ID that is taken
        found, _ = find(port, pairs, [a, b], lat, args.timeout_ms, attempts=2, extra_ms=KNOWN_SERVO_WAIT_MS)
        for i in (a, b):
            if any(f.id == i and f.duplicate for f in found):
                print(duplicate_text(i) + "; connect one servo at a time: nothing changed")
                return 1
        src = [f for f in found if f.id == a]
        holders = [f for f in found if f.id == b]
        if not src:
            print(f"no servo answers to ID {a} on {args.port} at any baud or protocol: "
                  "polypod calibrate scan lists what answers")
            return 1
        if len(src) > 1:
            print(f"ID {a} answers as " + " and as ".join(f.where() for f in src) + ": two servos have this ID; "
                  "connect one at a time")
            return 1
        if holders:
            print(f"ID {b} is already taken by the " + " and the ".join(f.where() for f in holders)
                  + ": two servos must never share an ID; pick another --to, or renumber that servo first")
            return 1
        s = src[0]
        model = by_number(s.model_number)
        if model is None:
            print(f"ID {a} is a {s.model}, which polypod does not know: renumber it with Dynamixel Wizard")
            return 1
        if not Prompt(args.yes).confirm(f"Renumber the {s.where()}: ID {a} -> {b}?"):
            print("nothing changed")
            return 1
        patient(port, s.baud)
        if taken(port, b, s.protocol):      # where they would clash: once more, patiently
            print(f"ID {b} answers at {s.baud} bps, protocol {s.protocol}.0: it is taken; pick another --to")
            return 1
        if answer(port, a, s.protocol, attempts=3)[1]:
            print(duplicate_text(a) + "; connect one servo at a time: nothing changed")
            return 1
        if not Servo(port, a, model, protocol=s.protocol).set_id(b):
            print(f"the ID change of the {s.where()} is not confirmed: run polypod calibrate scan and try again")
            return 1
    finally:
        port.close()
    print(f"ID {a} -> {b}: {s.where()}")
    return 0


# ---------------------------------------------------------------- setup
def setup_cmd(args) -> int:
    from polypod.boards.servos import MODELS
    from polypod.hal.dynamixel import configure_servo
    from polypod.hal.dynamixel_servo import Servo
    board = load(args)
    for bus in board.buses:
        joints = [j for j in board.joints if j.bus == bus.name]
        if not joints:
            continue
        for j in joints:
            m = MODELS[j.model]
            if bus.baud not in m.baud_codes:
                raise CalibrationError(f"{board.path}: buses.{bus.name}.baud: an {j.model} ({j.name}) cannot run at "
                                       f"{bus.baud} bps; use 1000000")
        lat = _latency(bus.device, bus.latency_ms)
        port = _open(bus.device, bus.baud, lat, bus.name)
        try:
            pairs = sorted(combos(), key=lambda bp: bp[0] != bus.baud)  # most are at the board's baud already
            ids = [j.id for j in joints]
            found, _ = find(port, pairs, ids, lat, args.timeout_ms, progress=_progress())
            # a second look for the silent ones only: one lost reply must not fail the setup
            silent = [i for i in ids if not any(f.id == i for f in found)]
            if silent:
                found += find(port, pairs, silent, lat, args.timeout_ms, extra_ms=KNOWN_SERVO_WAIT_MS)[0]
            where = {}
            problems = []
            # the last look, patient, at the board's baud: a silent 1.0 servo may be one left at
            # status return level 0, which answers bare pings only
            silenced = {}
            port.set_baud(bus.baud)
            for j in joints:
                if not any(f.id == j.id for f in found):
                    p = MODELS[j.model].protocol
                    model, pings_only = recheck(port, j.id, p)
                    if model is not None:
                        found.append(Found(j.id, model, p, bus.baud))
                    elif pings_only:
                        silenced[j.name] = pings_only_text(j.id, bus.device)
            for j in joints:
                m = MODELS[j.model]
                hits = [f for f in found if f.id == j.id]
                if any(f.duplicate for f in hits):
                    problems.append(f"{j.name}: {duplicate_text(j.id)}; renumber one (polypod calibrate set-id, "
                                    "one servo connected at a time)")
                elif j.name in silenced:
                    problems.append(f"{j.name}: {silenced[j.name]}")
                elif not hits:
                    problems.append(f"{j.name} (ID {j.id}, {j.model}) does not answer at any baud or protocol: "
                                    "check its cable and power, or renumber it (polypod calibrate scan, set-id)")
                elif len(hits) > 1:
                    problems.append(f"ID {j.id} ({j.name}) answers as " + " and as ".join(f.where() for f in hits)
                                    + ": two servos have one ID; renumber one (polypod calibrate set-id)")
                elif hits[0].model_number != m.number or hits[0].protocol != m.protocol:
                    problems.append(f"{j.name} (ID {j.id}) is the {hits[0].where()} but the board says "
                                    f"{j.model} (protocol {m.protocol}.0): fix joints.{j.name}.model or the servo")
                else:
                    where[j.name] = hits[0]
            # The one clash that matters: a servo moved to the board's baud must find its ID
            # free there. A missed ping above must not hide that, so ask patiently again.
            patient(port, bus.baud)
            for j in joints:
                f = where.get(j.name)
                if f and f.baud != bus.baud and taken(port, j.id, f.protocol):
                    problems.append(f"ID {j.id} ({j.name}) answers as the {f.where()} and again at {bus.baud} bps, "
                                    f"protocol {f.protocol}.0: two servos have one ID; renumber one "
                                    "(polypod calibrate set-id)")
            if problems:
                print(f"bus {bus.name} ({bus.device}): nothing written:")
                for p in problems:
                    print("  " + p)
                return 1
            moving = sorted({f.baud for f in where.values()} - {bus.baud})
            if not Prompt(args.yes).confirm(
                    f"Set up {len(joints)} servos on bus {bus.name} ({bus.device})"
                    + (f", moving those at {', '.join(map(str, moving))} bps to {bus.baud} bps" if moving else "")
                    + "?"):
                print("nothing changed")
                return 1
            for baud in sorted({f.baud for f in where.values()}, key=lambda b: b == bus.baud):
                patient(port, baud)
                group = [j for j in joints if where[j.name].baud == baud]
                for j in group:
                    configure_servo(port, j, f"bus {bus.name} ({bus.device} at {baud} bps)")
                if baud != bus.baud:
                    # baud last: the servo answers at the new rate from its next packet on. The
                    # two axes of a 2XL430 share it, so the second axis may already be gone.
                    for j in group:
                        Servo.of(port, j).set_baud(bus.baud)
            patient(port, bus.baud)
            silent = [j for j in joints if not Servo.of(port, j).answers_as_board_says()]
            if silent:
                print(f"bus {bus.name}: " + ", ".join(f"{j.name} (ID {j.id})" for j in silent)
                      + f" do not answer at {bus.baud} bps after setup: run polypod calibrate setup again")
                return 1
        finally:
            port.close()
        print(f"bus {bus.name} ({bus.device}): {len(joints)} servos set up at {bus.baud} bps: return delay 0, "
              "status return level 2, position mode, joint limits from the board")
    return 0


# ---------------------------------------------------------------- zero
def zero_cmd(args) -> int:
    from polypod.boards import check_writable
    from polypod.hal.dynamixel_servo import Servo
    board = load(args)
    check_writable(board)            # before the robot is posed: the result could not be written
    ports = _open_board_ports(board)
    try:
        if not _torque_off_all(board, ports):
            return 1
        if not Prompt(args.yes).wait(
                "Torque is off. Set the robot in its neutral pose: body straight and level, every shoulder "
                "square to the body, both legs of each module down."):
            print("stopped: nothing written")
            return 1
        offsets, bad = {}, []
        for j in board.joints:
            # offset = the joint angle the servo reads at neutral with no offset applied
            off = Servo.of(ports[j.bus], j).joint_deg(offset=False)
            if off is None:
                print(f"{j.name} (ID {j.id}) did not report its position: nothing written; check its cable")
                return 1
            offsets[j.name] = round(off, 3)
            if abs(off) > MAX_OFFSET_DEG:
                bad.append(f"{j.name} (ID {j.id}) is {off:+.1f} deg from its centre at neutral (at most "
                           f"{MAX_OFFSET_DEG:g}): check the pose, or re-seat its horn")
    finally:
        for p in ports.values():
            p.close()
    if bad:
        return _nothing_written(bad)
    path = write_calibration(board, offsets_deg=offsets, step="zeroed")
    for name, off in offsets.items():
        print(f"{name:<14} {off:+8.2f} deg")
    print(f"wrote {path}")
    return 0


def _nothing_written(problems: list[str]) -> int:
    print("nothing written:")
    for line in problems:
        print("  " + line)
    return 1


def _open_board_ports(board) -> dict:
    ports = {}
    try:
        for bus in board.buses:
            if any(j.bus == bus.name for j in board.joints):
                ports[bus.name] = _open(bus.device, bus.baud, bus.latency_ms, bus.name)
                patient(ports[bus.name])
    except BaseException:
        for p in ports.values():
            p.close()
        raise
    return ports


# ---------------------------------------------------------------- contacts
def _sample(contacts, n: int) -> list[list[int]]:
    """n fresh readings per leg (none where the chip did not answer). A chip that reads its
    inputs in turn holds the others' last readings: those from before the prompt are
    read out first, and each of the n readings takes one turn of every input."""
    out = [[] for _ in contacts.board.legs]
    turn = contacts.reads_per_refresh
    for _ in range(turn):
        contacts.read()
        time.sleep(0.005)
    for k in range(n * turn):
        reading = contacts.read()
        for i, c in enumerate(reading.counts):
            if c is not None:
                out[i].append(c)
        if k + 1 < n * turn:
            time.sleep(0.005)  # a fresh conversion (an MPR121 samples every 1 ms, an ADS1115 in 1.2 ms)
    return out


def contacts_cmd(args) -> int:
    from polypod.hal.interfaces import MonotonicClock
    from polypod.boards import check_writable
    from polypod.hal.drivers import contacts_class
    board = load(args)
    check_writable(board)
    if args.yes:
        raise CalibrationError("contacts needs the robot lifted, then standing: run it without --yes "
                               "(the two answers come from stdin)")
    if args.samples < 1:
        raise CalibrationError(f"--samples {args.samples}: give at least 1 reading per state")
    contacts = contacts_class(board)(board, MonotonicClock(), emit=lambda *a, **k: None)
    contacts.configure()
    prompt = Prompt()
    try:
        if not prompt.wait("Hold the robot off the ground, every toe in the air."):
            print("stopped: nothing written")
            return 1
        lifted = _sample(contacts, args.samples)
        if not prompt.wait("Stand the robot on flat ground, every toe down."):
            print("stopped: nothing written")
            return 1
        standing = _sample(contacts, args.samples)
    finally:
        contacts.close()
    thresholds, bad, rows = {}, [], []
    sensor = board.sensors.model
    sign = 1 if sensor.contact_below else -1      # MPR121: a pressed toe reads lower; an FSR: higher
    for leg, up, down in zip(board.legs, lifted, standing):
        where = f"{leg.name} (chip {leg.chip}, {sensor.input_word} {leg.electrode})"
        if not up or not down:
            bad.append(f"{where}: no reading: check the chip's cable")
            continue
        # the standing reading nearest the lifted ones, and the lifted one nearest the standing
        near, far = (max(down), min(up)) if sign > 0 else (min(down), max(up))
        gap = sign * (far - near)
        if gap < sensor.min_separation_counts:
            bad.append(f"{where}: lifted {min(up)}..{max(up)}, standing {min(down)}..{max(down)} counts do not "
                       f"separate (need {sensor.min_separation_counts}): check its {sensor.input_word} wire and toe")
            continue
        # a quarter of the way from standing to lifted: contact means pressed nearly home
        thresholds[leg.name] = max(1, min(sensor.counts_max, round(near + sign * THRESHOLD_FRACTION * gap)))
        rows.append(f"{leg.name:<4} lifted {'>=' if sign > 0 else '<='} {far:>4}  standing "
                    f"{'<=' if sign > 0 else '>='} {near:>4}  threshold {thresholds[leg.name]:>4}")
    if bad:
        return _nothing_written(bad)
    path = write_calibration(board, thresholds_counts=thresholds, step="contacts")
    print("\n".join(rows))
    print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------- range
RANGE_MARGIN_DEG = 2.0          # the limits stop this far inside the range measured by hand
MAX_MARGIN_DEG = 20.0
MIN_TRAVEL_DEG = 5.0            # a joint moved less than this was not moved through its range
# what the gait and the controller command at most, either way, per joint role
GAIT_REACH = {"body_yaw": ("gait", "body_amplitude"), "body_pitch": ("controller", "a_v_max"),
              "leg_yaw": ("gait", "leg_amplitude"), "leg_lift": ("gait", "lift_angle")}


def _torque_off_all(board, ports) -> bool:
    """Every board servo answers and has torque off (else the reason is printed)."""
    from polypod.hal.dynamixel_servo import Servo
    missing = [j for j in board.joints if not Servo.of(ports[j.bus], j).answers_as_board_says()]
    if missing:
        print("no answer from " + ", ".join(f"{j.name} (ID {j.id})" for j in missing)
              + ": nothing written; polypod doctor shows why")
        return False
    for j in board.joints:
        if not Servo.of(ports[j.bus], j).torque(False):
            print(f"{j.name} (ID {j.id}) did not take torque off: nothing written; run polypod calibrate "
                  "setup (status return level), or check it for a hardware error")
            return False
    return True


def _watch(ports, joints, seen: dict, stop, failed: list) -> None:
    """Read the joints' present angles (degrees about neutral, the board's offsets applied)
    until `stop` is set, widening seen[name] = [lowest, highest]. A lost reply is skipped;
    a port that fails goes into `failed`."""
    from polypod.hal.dynamixel_servo import Servo
    from polypod.hal.interfaces import HalError
    servos = [Servo.of(ports[j.bus], j) for j in joints]
    while not stop.is_set():
        for j, servo in zip(joints, servos):
            try:
                deg = servo.joint_deg(retries=0)
            except HalError as e:
                failed.append(str(e))
                return
            if deg is not None:
                span = seen.setdefault(j.name, [deg, deg])
                span[0], span[1] = min(span[0], deg), max(span[1], deg)


def _record(ports, joints, instruction: str, seen: dict) -> bool:
    """Watch `joints` while the operator moves them and until Enter; False when stopped."""
    import threading
    stop, failed = threading.Event(), []
    watcher = threading.Thread(target=_watch, args=(ports, joints, seen, stop, failed), daemon=True)
    watcher.start()
    try:
        answered = Prompt().wait(instruction)
    finally:                     # Ctrl-C at the prompt too: the port is the watcher's until it stops
        stop.set()
        watcher.join()
    if failed:
        raise CalibrationError(f"reading the servos failed ({failed[0]}): nothing written")
    return answered


def range_cmd(args) -> int:
    from pathlib import Path
    import tomllib

    from polypod.boards import BoardError, build_board, check_writable, read_calibration
    from polypod.boards.files import write_atomic
    from polypod.boards.edit import set_joint_limits
    board = load(args)
    check_writable(board)            # before the joints are moved: the result could not be written
    if args.yes:
        raise CalibrationError("range needs the joints moved by hand, Enter when done: run it without --yes")
    offsets = read_calibration(board)[0]
    unzeroed = [j.name for j in board.joints if j.name not in offsets]
    if unzeroed:
        raise CalibrationError(f"{board.calibration_path or 'the calibration file'} has no offset for "
                               f"{unzeroed[0]}{' and others' if len(unzeroed) > 1 else ''}: the limits are angles "
                               f"about the neutral pose, so run polypod calibrate zero --board {board.path} first")
    unknown = [n for n in args.joint if n not in board.joint_names]
    if unknown:
        raise CalibrationError(f"--joint {unknown[0]}: {board.name} has no such joint; its joints are "
                               f"{board.joints[0].name} .. {board.joints[-1].name} (roles body_yaw, body_pitch, "
                               "leg_yaw, leg_lift, modules from 1 at the head)")
    joints = [j for j in board.joints if j.name in args.joint] if args.joint else list(board.joints)
    seen: dict[str, list[float]] = {}
    ports = _open_board_ports(board)
    try:
        if not _torque_off_all(board, ports):
            return 1
        groups = [[j] for j in joints] if args.each else [joints]
        for group in groups:
            what = f"{group[0].name} (ID {group[0].id})" if len(group) == 1 else \
                f"each of the {len(group)} joints" if len(group) == len(board.joints) else \
                ", ".join(j.name for j in group)
            if not _record(ports, group, f"Torque is off. Move {what} slowly to both ends of its range, by hand.",
                           seen):
                print("stopped: nothing written")
                return 1
            if args.each and group[0].name in seen:
                lo, hi = seen[group[0].name]
                print(f"{group[0].name:<14} {lo:+7.1f} .. {hi:+7.1f} deg")
    finally:
        for p in ports.values():
            p.close()
    limits, bad = {}, []
    margin = args.margin_deg
    for j in joints:
        if j.name not in seen:
            bad.append(f"{j.name} (ID {j.id}) did not report its position: check its cable")
            continue
        lo, hi = seen[j.name]
        # inward to 0.1 deg: the limits stay inside what the joint was seen to reach
        new = (math.ceil(round((lo + margin) * 10, 6)) / 10, math.floor(round((hi - margin) * 10, 6)) / 10)
        if hi - lo < MIN_TRAVEL_DEG:
            bad.append(f"{j.name} moved only {hi - lo:.1f} deg ({lo:+.1f} .. {hi:+.1f}): move it to both ends "
                       f"of its range" + ("" if args.joint else ", or leave it out (--joint NAME picks joints)"))
        elif not new[0] < 0 < new[1]:
            bad.append(f"{j.name} reached {lo:+.1f} .. {hi:+.1f} deg, which with the {margin:g} deg margin does "
                       "not contain its neutral 0: move it through neutral both ways, or check its offset "
                       "(polypod calibrate zero)")
        else:
            limits[j.name] = new
    if bad:
        return _nothing_written(bad)
    path = Path(board.path)
    # the bytes as they are: a CRLF board stays CRLF (read_text would turn it into LF)
    text, old = set_joint_limits(path.read_bytes().decode("utf-8"), str(path), limits)
    try:
        build_board(tomllib.loads(text), str(path))     # the loader's own checks (the servo's range)
    except BoardError as e:
        raise CalibrationError(f"{e}: nothing written") from None
    print(f"{'joint':<14} {'was (deg)':>16}   {'now (deg)':>16}   {'measured (deg)':>16}")
    for name, (lo, hi) in limits.items():
        was = f"{old[name][0]} .. {old[name][1]}"
        print(f"{name:<14} {was:>16}   {lo:+6.1f} .. {hi:+6.1f}   {seen[name][0]:+6.1f} .. {seen[name][1]:+6.1f}")
    print(f"(was: the board's limits until now, ASSUMPTIONS in the shipped boards; now: the measured range less "
          f"{margin:g} deg at each end)")
    for name, (lo, hi) in limits.items():
        section, key = GAIT_REACH[board.joint(name).role]
        reach = math.degrees(getattr(getattr(board, section), f"{key}_rad"))
        if -reach < lo or hi < reach:
            print(f"note: {name} is now {lo:+.1f} .. {hi:+.1f} deg but the gait takes it to +-{reach:g} deg "
                  f"({section}.{key}_deg): it will be held at its limit there")
    try:
        write_atomic(path, text)
    except OSError as e:
        raise CalibrationError(f"{path}: could not write the board ({e.strerror or e}); the old file is "
                               "unchanged: check the folder is writable (sudo?) and run the step again") from None
    print(f"wrote {path}; to put the new limits into the servos too: polypod calibrate setup --board {path}")
    return 0


# ---------------------------------------------------------------- check
def frame(board, ports: dict, contacts, closed: dict | None = None) -> tuple[str, int]:
    """One view of the robot: (text, number of problems). Reads only; writes nothing.
    `closed`: {bus name: why it did not open}, said once for all its servos."""
    from polypod.hal.dynamixel_servo import Servo
    from polypod.hal.dynamixel_table import ticks_to_joint
    from polypod.hal.interfaces import CONTACT
    lines = [f"{board.name}   {datetime.now().strftime('%H:%M:%S')}",
             f"{'joint':<14} {'ID':>3} {'deg':>7} {'volt':>5} {'temp':>5}  status"]
    problems = 0
    for name, why in (closed or {}).items():
        n = sum(j.bus == name for j in board.joints)
        lines.append(f"bus {name} not open, its {n} servos not read: {why}")
        problems += 1
    for j in board.joints:
        port = ports.get(j.bus)
        if port is None:
            if j.bus not in (closed or {}):
                lines.append(f"{j.name:<14} {j.id:>3} {'':>7} {'':>5} {'':>5}  bus not open")
                problems += 1
            continue
        health = Servo.of(port, j).health(retries=2)       # a lost reply is no servo fault
        if health is None:
            lines.append(f"{j.name:<14} {j.id:>3} {'--':>7} {'--':>5} {'--':>5}  no reply")
            problems += 1
            continue
        errors = health.problems(board.safety.min_voltage_v)
        problems += bool(errors)
        angle = math.degrees(ticks_to_joint(j, health.ticks))
        lines.append(f"{j.name:<14} {j.id:>3} {angle:>+7.1f} {health.voltage_v:>4.1f}V {health.temperature_c:>4.0f}C  "
                     + (", ".join(errors) or "ok"))
    lines.append("")
    if isinstance(contacts, str):
        lines.append(f"contacts: {contacts}")
        problems += 1
    else:
        reading = contacts.read()
        lines.append(f"{'leg':<4} {'counts':>6} {'threshold':>9}  contact")
        for leg, c, s in zip(board.legs, reading.counts, reading.states):
            state = "no reading" if c is None else ("CONTACT" if s == CONTACT else "-")
            problems += c is None
            lines.append(f"{leg.name:<4} {'--' if c is None else c:>6} {leg.threshold_counts:>9}  {state}")
    return "\n".join(lines), problems


def check_cmd(args) -> int:
    from polypod.hal.drivers import contacts_class
    from polypod.hal.interfaces import HalError, MonotonicClock
    board = load(args)
    ports, closed = {}, {}
    for bus in board.buses:
        try:
            ports.update(_open_board_ports(replace(board, buses=(bus,))))
        except HalError as e:
            closed[bus.name] = str(e)
    contacts = contacts_class(board)(board, MonotonicClock(), emit=lambda *a, **k: None)
    try:
        contacts.configure()
    except HalError as e:
        contacts = str(e)
    try:
        while True:
            text, problems = frame(board, ports, contacts, closed)
            if args.once:
                print(text)
                return 1 if problems else 0
            sys.stdout.write("\x1b[H\x1b[2J" + text + "\n(Ctrl-C to leave)\n")
            sys.stdout.flush()
            time.sleep(args.interval)
    except KeyboardInterrupt:
        print()
        return 0
    finally:
        for p in ports.values():
            p.close()
        if not isinstance(contacts, str):
            contacts.close()


# ---------------------------------------------------------------- CLI
def _guard(fn):
    """HAL misconfiguration is one line and exit 1, never a traceback."""
    def run(args) -> int:
        from polypod.hal.interfaces import HalError
        try:
            return fn(args)
        except HalError as e:
            print(f"polypod calibrate {args.step}: {e}", file=sys.stderr)
            return 1
    return run


TIMEOUT_MS = number(0, 10000, lo_open=True)


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="find, renumber and set up servos; zero joints; calibrate toes",
                       description="Calibrate the robot step by step (README, On the robot). Every step is safe "
                                   "to stop: results are written at its end, atomically.")
    steps = p.add_subparsers(dest="step", metavar="STEP")
    steps.required = True

    s = steps.add_parser("scan", help="list every servo on a port (all bauds, both protocols)",
                         description="List every servo on a port: all baud rates, both protocols; what did not "
                                     "answer is asked again, patiently. Exit 1 on a duplicate ID, when nothing "
                                     "answers, or when a servo of --board is not found.")
    s.add_argument("--port", default=None,
                   help="serial device, e.g. /dev/ttyUSB0 (default: the --board's buses, else every serial port)")
    s.add_argument("--board", default=None,
                   help="a board (name or .toml file): say which of its servos were not found, exit 1 if any")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a --board value")
    s.add_argument("--baud", type=int, action="append", default=None, choices=SERVO_BAUDS, metavar="BAUD",
                   help="only this baud (repeatable): one a servo can have, " + ", ".join(map(str, SERVO_BAUDS)))
    s.add_argument("--protocol", type=int, choices=(1, 2), action="append", default=None,
                   help="only this protocol (repeatable)")
    from polypod.cli.common import add_json_option
    add_json_option(s, "ok, ports: device, servos (id, model, protocol, baud), duplicate_ids, missing")
    s.add_argument("--max-id", type=_id_type, default=253, metavar="0..253",
                   help="highest ID to ping (default 253)")
    s.add_argument("--timeout-ms", type=TIMEOUT_MS, default=None,
                   help="reply timeout per ping, more than 0 and at most 10000 ms (default: from the baud)")
    s.set_defaults(func=_guard(scan_cmd))

    s = steps.add_parser("set-id", help="renumber one servo, never onto a used ID")
    s.add_argument("--port", required=True, help="serial device, e.g. /dev/ttyUSB0")
    s.add_argument("--from", dest="from_id", type=_id_type, required=True, metavar="ID", help="its ID now, 0..253")
    s.add_argument("--to", dest="to_id", type=_id_type, required=True, metavar="ID", help="its new ID (0..252)")
    s.add_argument("--timeout-ms", type=TIMEOUT_MS, default=None, help=argparse_hidden())
    s.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    s.set_defaults(func=_guard(set_id_cmd))

    s = steps.add_parser("setup", help="the board's servo settings and baud rate")
    add_board_options(s, default=None)
    s.add_argument("--timeout-ms", type=TIMEOUT_MS, default=None, help=argparse_hidden())
    s.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    s.set_defaults(func=_guard(setup_cmd))

    s = steps.add_parser("zero", help="record each joint's offset in the neutral pose (torque off)")
    add_board_options(s, default=None)
    s.add_argument("--yes", action="store_true", help="the robot is in its neutral pose already: do not wait")
    s.set_defaults(func=_guard(zero_cmd))

    s = steps.add_parser("range", help="record each joint's range of motion by hand (torque off) as its limits",
                         description="Torque off, move each joint by hand to both ends of its range and press "
                                     "Enter: the lowest and highest angle read (about neutral, with the offsets "
                                     "of calibrate zero), less a margin, become the joint's min_deg and max_deg "
                                     "in the board file. Every other line of the file is kept.")
    add_board_options(s, default=None)
    s.add_argument("--margin-deg", type=number(0, MAX_MARGIN_DEG), default=RANGE_MARGIN_DEG,
                   help=f"how far inside the measured range the limits stop, 0..{MAX_MARGIN_DEG:g} deg "
                        f"(default {RANGE_MARGIN_DEG:g})")
    s.add_argument("--joint", action="append", default=[], metavar="NAME",
                   help="only this joint (repeatable), e.g. body_yaw_3; the others keep their limits")
    s.add_argument("--each", action="store_true", help="one joint at a time, Enter after each (default: all at once)")
    s.add_argument("--yes", action="store_true", help=argparse_hidden())
    s.set_defaults(func=_guard(range_cmd))

    s = steps.add_parser("contacts", help="per-leg toe thresholds from lifted and standing readings")
    add_board_options(s, default=None)
    s.add_argument("--samples", type=number(1, 10000, integer=True), default=CONTACT_SAMPLES,
                   help=f"readings per state, 1..10000 (default {CONTACT_SAMPLES})")
    s.add_argument("--yes", action="store_true", help=argparse_hidden())
    s.set_defaults(func=_guard(contacts_cmd))

    s = steps.add_parser("check", help="live view of joint angles, contacts and servo health")
    add_board_options(s, default=None)
    s.add_argument("--once", action="store_true", help="print one frame and exit (1 if anything is wrong)")
    s.add_argument("--interval", type=number(0.01, 60), default=CHECK_INTERVAL_S,
                   help="seconds between frames, 0.01..60")
    s.set_defaults(func=_guard(check_cmd))

