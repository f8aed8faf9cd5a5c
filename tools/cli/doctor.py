"""`polypod doctor --board B`: is this robot ready to walk? Each finding with its fix.

Checks, in the order a fresh robot meets them: the serial device (present, yours
to open), its USB latency timer, every servo (answers at the board's baud, the
right model, no hardware error, enough voltage), the I2C bus and every MPR121, the
calibration file (present, complete, for this board), and the loop rate against
the bus budget. Exit 1 while any problem remains. Reads only, except a soft reset
of each MPR121 (its presence check), which the firmware repeats at start-up.
"""
from __future__ import annotations

import grp
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from polypod.boards import read_calibration
from polypod.cli import EXIT_PROBLEM
from polypod.cli.common import add_board_options, add_json_option, argparse_hidden, print_json
from polypod.hal.dynamixel_scan import answer, combos, duplicate_text, find, patient


@dataclass
class Finding:
    level: str           # "ok" | "warn" | "FAIL"
    what: str
    fix: str = ""


def ok(what: str) -> Finding:
    return Finding("ok", what)


def fail(what: str, fix: str = "") -> Finding:
    return Finding("FAIL", what, fix)


def skipped(what: str, why: str) -> Finding:
    """A check that could not run: said, so that silence never reads as a pass."""
    return Finding("skip", f"{what}: not checked, {why}")


def warn(what: str, fix: str = "") -> Finding:
    return Finding("warn", what, fix)


# ---------------------------------------------------------------- board
def load_for_doctor(args) -> tuple[object | None, list[Finding]]:
    """The board; a broken calibration file is a finding (and the board is checked
    without it), not the end of the checks. No board: (None, [the finding])."""
    from polypod import boards
    try:
        return boards.load_board(args.board, args.set), []
    except boards.BoardError as e:
        try:
            path = boards.resolve(args.board)
        except boards.BoardError:
            return None, [fail(str(e))]
        cal = boards.calibration_path_for(path)
        if not (os.path.lexists(cal) and str(e).startswith(str(cal))):
            return None, [fail(str(e), "edit the board file")]
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
        for item in args.set:
            boards.apply_override(raw, item, str(path))
        board = boards.build_board(raw, str(path))
        if not cal.is_file():        # a directory or a dangling link where the file should be
            return board, [fail(str(e), f"remove {cal}, then run polypod calibrate zero and contacts")]
        return board, [fail(str(e), f"fix that entry, or move {cal} away and run polypod calibrate zero and "
                                    "contacts again")]


# ---------------------------------------------------------------- serial
def device_findings(device: str, key: str) -> list[Finding]:
    if not os.path.exists(device):
        return [fail(f"serial device {device} not found",
                     f"plug in the USB adapter (ls /dev/ttyUSB* /dev/serial/by-id) or set {key} in the board")]
    if not os.access(device, os.R_OK | os.W_OK):
        try:
            group = grp.getgrgid(os.stat(device).st_gid).gr_name
        except KeyError:
            group = "dialout"
        return [fail(f"{device}: you may not read and write it",
                     f"add yourself to its group: sudo usermod -aG {group} $USER, then log in again")]
    return [ok(f"serial device {device} is there and yours to open")]


def latency_findings(device: str, allowance_ms: float, sysfs_root: str) -> list[Finding]:
    from polypod.hal.dynamixel_port import latency_timer_ms, latency_timer_path
    lat = latency_timer_ms(device, sysfs_root)
    name = os.path.basename(os.path.realpath(device))
    if lat is None:
        if name.startswith("ttyUSB"):
            return [warn(f"{device}: cannot read its USB latency timer",
                         f"check {sysfs_root}/bus/usb-serial/devices/{name}/latency_timer reads 1")]
        return [ok(f"{device}: no USB latency timer to set (not an FTDI adapter)")]
    path = latency_timer_path(device, sysfs_root)
    if lat > max(1.0, allowance_ms):
        return [fail(f"{device}: USB latency timer is {lat} ms: every servo reply waits up to that long",
                     "install the udev rule (sudo polypod service install --board ...), then replug the adapter; "
                     f"for now: echo 1 | sudo tee {path}")]
    return [ok(f"{device}: USB latency timer {lat} ms")]


def servo_findings(board, bus, port, board_arg: str) -> list[Finding]:
    from polypod.boards.servos import MODELS, product
    from polypod.hal.dynamixel_servo import Servo
    joints = [j for j in board.joints if j.bus == bus.name]
    out, missing, twins = [], [], []
    patient(port)
    for j in joints:
        m = MODELS[j.model]
        model, duplicate = answer(port, j.id, m.protocol, attempts=3)
        if duplicate:
            twins.append(j)
            out.append(fail(f"{j.name}: {duplicate_text(j.id)}",
                            f"disconnect all but one servo with ID {j.id} and renumber the others "
                            f"(polypod calibrate set-id --port {bus.device})"))
            continue
        if model is None:
            missing.append(j)
            continue
        if model != m.number:
            out.append(fail(f"{j.name} (ID {j.id}) is a {product(model)}, the board says {product(m.number)}",
                            f"fit the right servo, or fix joints.{j.name}.model in the board"))
            continue
        # input voltage, and the error bits (1.0: status byte of the read; 2.0: hardware error status)
        health = Servo.of(port, j).health(with_position=False)
        if health is None:
            out.append(fail(f"{j.name} (ID {j.id}) answers a ping but not a read",
                            f"polypod calibrate setup --board {board_arg} (status return level)"))
            continue
        volt = health.voltage_v
        if health.errors:
            out.append(fail(f"{j.name} (ID {j.id}): {', '.join(health.errors)}",
                            "let it cool, check its load and supply, then power-cycle it (a Protocol 2.0 servo "
                            "clears its error only at a reboot: polypod servo reboot)"))
        if volt < board.safety.min_voltage_v:
            out.append(fail(f"{j.name} (ID {j.id}): input {volt:.1f} V, below safety.min_voltage_v "
                            f"{board.safety.min_voltage_v:g} V", "charge the battery or check the supply and cables"))
    if missing:
        # where are they? (a servo at another baud only needs `calibrate setup`)
        others = [bp for bp in combos() if bp[0] != bus.baud]
        found, _ = find(port, others, [j.id for j in missing], port.latency_ms)
        for j in missing:
            at = [f for f in found if f.id == j.id]
            if at:
                out.append(fail(f"{j.name} (ID {j.id}) does not answer at {bus.baud} bps, but ID {j.id} answers as "
                                + " and as ".join(f.where() for f in at),
                                f"polypod calibrate setup --board {board_arg}"))
            else:
                out.append(fail(f"{j.name} (ID {j.id}, {product(MODELS[j.model].number)}) does not answer",
                                f"check its cable and power; polypod calibrate scan --port {bus.device} lists what "
                                "answers"))
    answering = len(joints) - len(missing) - len(twins)     # a duplicate ID is not a servo answering
    if answering:
        out.insert(0, ok(f"bus {bus.name}: {answering} of {len(joints)} servos answer at {bus.baud} bps"))
    return out


def bus_findings(board, board_arg: str, sysfs_root: str) -> list[Finding]:
    from polypod.hal.dynamixel_port import open_port
    from polypod.hal.interfaces import HalConfigError
    out = []
    for bus in board.buses:
        if not any(j.bus == bus.name for j in board.joints):
            continue
        here = device_findings(bus.device, f"buses.{bus.name}.device")
        out += here
        n = sum(j.bus == bus.name for j in board.joints)
        servos = f"the {n} servos of bus {bus.name} (answer, model, errors, voltage)"
        if here[0].level == "FAIL":
            out.append(skipped(servos, f"{bus.device} cannot be opened"))
            continue
        out += latency_findings(bus.device, bus.latency_ms, sysfs_root)
        try:
            port = open_port(bus.device, bus.baud, bus.latency_ms, bus.name)
        except HalConfigError as e:
            busy = "busy" in str(e)
            out.append(fail(str(e), "sudo systemctl stop polypod (the service holds the port)" if busy else ""))
            out.append(skipped(servos, f"{bus.device} did not open"))
            continue
        try:
            out += servo_findings(board, bus, port, board_arg)
        finally:
            port.close()
    return out


# ---------------------------------------------------------------- I2C
def i2c_findings(board) -> list[Finding]:
    from polypod.hal.drivers import sensor_module
    from polypod.hal.i2c_contacts import bus_path, open_bus
    from polypod.hal.interfaces import HalConfigError
    path = bus_path(board.sensors.i2c_bus)
    n = len(board.sensors.chips)
    product = sensor_module(board).PRODUCT
    chips = f"the {n} {product} chip{'s' if n != 1 else ''} (answer, identity)"
    if not os.path.exists(path):
        return [fail(f"I2C bus {path} not found",
                     "enable I2C (Raspberry Pi: sudo raspi-config nonint do_i2c 0, or dtparam=i2c_arm=on in "
                     "config.txt, then reboot) or set sensors.i2c_bus in the board"),
                skipped(chips, f"no I2C bus {path}")]
    if not os.access(path, os.R_OK | os.W_OK):
        return [fail(f"I2C bus {path}: you may not read and write it",
                     "add yourself to the i2c group: sudo usermod -aG i2c $USER, then log in again"),
                skipped(chips, f"{path} cannot be opened")]
    try:
        bus = open_bus(board.sensors.i2c_bus)
    except HalConfigError as e:
        return [fail(str(e)), skipped(chips, f"{path} did not open")]
    out = [ok(f"I2C bus {path} opens")]
    try:
        for chip in board.sensors.chips:
            legs = [leg.name for leg in board.legs if leg.chip == chip.name]
            where = f"{product} {chip.name} at 0x{chip.address:02X} (legs {', '.join(legs) or 'none'})"
            try:
                found = sensor_module(board).identify(bus, chip.address)
            except OSError:
                out.append(fail(f"{where} does not answer",
                                f"check its wiring (SDA, SCL, 3.3 V, GND) and ADDR pin (i2cdetect -y shows what "
                                f"answers) or sensors.chips.{chip.name}.address in the board"))
                continue
            if found:
                out.append(fail(f"{where}: {found}", "another device has this address: change one of them"))
            else:
                out.append(ok(f"{where} answers"))
    finally:
        bus.close()
    return out


# ---------------------------------------------------------------- calibration, budget
def calibration_findings(board, board_arg: str) -> list[Finding]:
    from polypod import boards
    expected = boards.calibration_path_for(Path(board.path))
    if not board.calibration_path and boards.is_shipped(board):
        return [fail(f"no calibration file: {board.name} is the shipped board, read-only inside the package",
                     f"polypod board copy {board.name} ~/{board.name}.toml, then polypod calibrate zero and "
                     f"contacts --board ~/{board.name}.toml (on the robot: sudo polypod service install --board "
                     f"{board.name} copies it to /etc/polypod)")]
    if not board.calibration_path:
        return [fail(f"no calibration file ({expected})", f"polypod calibrate zero --board {board_arg}, "
                                                            f"then polypod calibrate contacts --board {board_arg}")]
    try:
        offsets, thresholds, meta = read_calibration(board)
    except (OSError, boards.BoardError) as e:  # a broken file was already reported by the loader
        return [fail(f"{board.calibration_path}: {e}")]
    out = []
    no_offset = [j.name for j in board.joints if j.name not in offsets]
    no_threshold = [leg.name for leg in board.legs if leg.name not in thresholds]
    if no_offset:
        out.append(fail(f"{board.calibration_path}: no offset for {', '.join(no_offset)}",
                        f"polypod calibrate zero --board {board_arg}"))
    if no_threshold:
        out.append(fail(f"{board.calibration_path}: no threshold for {', '.join(no_threshold)}",
                        f"polypod calibrate contacts --board {board_arg}"))
    if meta.get("board") not in (None, board.name):
        out.append(warn(f"{board.calibration_path} was made for board {meta['board']!r}, this is {board.name!r}",
                        "run polypod calibrate zero and contacts for this robot"))
    if not out:
        out.append(ok(f"calibration {board.calibration_path}: every joint and leg"))
    return out


def budget_findings(board) -> list[Finding]:
    from polypod.hal.budget import BusBudgetError, check_rate, max_rate_hz
    try:
        check_rate(board)
    except BusBudgetError as e:
        return [fail(str(e))]
    return [ok(f"loop rate {board.loop.rate_hz:g} Hz fits the bus budget (at most {max_rate_hz(board):.0f} Hz)")]


def realtime_findings(board, sysfs_root: str, unit_path: str = "/etc/systemd/system/polypod.service") -> list[Finding]:
    """Will the loop get SCHED_FIFO and locked memory (under the service, and from this
    shell), and is the kernel PREEMPT_RT? Warnings, not problems: the robot walks either way."""
    from polypod.firmware.realtime import kernel_preempt_rt, permitted
    prio = board.loop.realtime_priority
    out = []
    if kernel_preempt_rt(sysfs_root):
        out.append(ok("kernel: PREEMPT_RT (wake-ups within tens of microseconds)"))
    else:
        out.append(warn(f"kernel: not PREEMPT_RT ({os.uname().release}): under load a tick can start a few ms late "
                        "even at SCHED_FIFO", "for sub-millisecond lateness boot a PREEMPT_RT kernel (Debian: "
                        "linux-image-rt-*; Raspberry Pi OS: a realtime kernel build)"))
    if prio == 0:
        return out + [ok("loop.realtime_priority = 0: the board asks for normal scheduling")]
    try:
        unit = Path(unit_path).read_text(encoding="utf-8")
    except OSError:
        unit = None
    if unit is not None:
        keys = dict(re.findall(r"^(CPUSchedulingPolicy|CPUSchedulingPriority|LimitRTPRIO|LimitMEMLOCK)=(\S+)",
                               unit, flags=re.M))
        rtprio = keys.get("LimitRTPRIO", "0")
        granted = keys.get("CPUSchedulingPolicy") == "fifo" or (rtprio.isdigit() and int(rtprio) >= prio)
        if granted and keys.get("LimitMEMLOCK") == "infinity":
            out.append(ok(f"polypod.service grants SCHED_FIFO priority {prio} and locked memory"))
        else:
            out.append(warn(f"{unit_path} does not grant SCHED_FIFO priority {prio} and locked memory",
                            "reinstall the unit: sudo polypod service install --board ..."))
    fifo, lock, why = permitted(prio)
    if fifo and lock:
        out.append(ok(f"from this shell too, run --hardware gets SCHED_FIFO priority {prio} and locked memory ({why})"))
    else:
        out.append(warn(f"from this shell run --hardware would get {'SCHED_FIFO' if fifo else 'normal scheduling'}, "
                        f"memory {'locked' if lock else 'not locked'} ({why})",
                        "walk it as the service (sudo systemctl start polypod), or as root"))
    return out


def running_loops(proc: str = "/proc") -> list[int]:
    """Process IDs of the `polypod run` processes on this machine (the service's included)."""
    pids = []
    for entry in os.listdir(proc):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"{proc}/{entry}/cmdline", "rb") as f:
                argv = [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
        except OSError:
            continue                      # gone meanwhile
        for k, a in enumerate(argv[:-1]):
            if (os.path.basename(a) == "polypod" or (a == "-m" and k + 1 < len(argv) and argv[k + 1] == "polypod")) \
                    and "run" in argv[k + 1:k + 3]:
                pids.append(int(entry))
                break
    return sorted(pids)


def memory_findings(proc: str = "/proc") -> list[Finding]:
    """What a running loop holds: its resident memory and the part locked (mlockall)."""
    from polypod.firmware.realtime import process_memory_mib
    out = []
    for pid in running_loops(proc):
        try:
            m = process_memory_mib(pid, proc)
        except OSError:
            continue
        out.append(ok(f"polypod run (process {pid}): resident {m.get('resident', 0):.0f} MiB, locked "
                      f"{m.get('locked', 0):.0f} MiB"))
    return out or [ok("no polypod run on this machine now (while one walks, its memory shows here)")]


# ---------------------------------------------------------------- CLI
def doctor(args) -> int:
    board, findings = load_for_doctor(args)
    calibration_broken = bool(findings)  # the board loaded, its calibration file did not
    if board is not None:
        findings += bus_findings(board, args.board, args.sysfs_root)
        findings += i2c_findings(board)
        if not calibration_broken:
            findings += calibration_findings(board, args.board)
        findings += budget_findings(board)
        findings += realtime_findings(board, args.sysfs_root)
        findings += memory_findings()
    problems = sum(f.level == "FAIL" for f in findings)
    skips = sum(f.level == "skip" for f in findings)
    if args.json:
        print_json({"board": board.name if board is not None else None, "ready": not problems, "problems": problems,
                    "skipped": skips, "findings": [{"level": f.level, "what": f.what, "fix": f.fix or None}
                                                   for f in findings]})
        return EXIT_PROBLEM if problems else 0
    for f in findings:
        print(f"{f.level:<5} {f.what}")
        if f.fix:
            print(f"      fix: {f.fix}")
    not_run = f", {skips} check{'s' if skips != 1 else ''} skipped" if skips else ""
    print(f"doctor: {problems} problem{'s' if problems != 1 else ''}{not_run}" if problems else "doctor: ready to walk")
    return EXIT_PROBLEM if problems else 0


def register(sub) -> None:
    p = sub.add_parser("doctor", help="check the robot: devices, servos, sensors, calibration, loop rate",
                       description="Check that the robot is ready to walk; each problem with its fix. "
                                   "Exit 1 while any remains.")
    add_board_options(p, default=None)
    p.add_argument("--sysfs-root", default="/sys", help=argparse_hidden())
    add_json_option(p, "board, ready, problems, skipped, findings: level, what, fix")
    p.set_defaults(func=doctor)


