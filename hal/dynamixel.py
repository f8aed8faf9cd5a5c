"""The Dynamixel joints backend: every model of the catalogue, Protocol 1.0 and 2.0.

Per tick and bus:

    write: ONE sync write per protocol (goal positions), no reply, sent together
           in one frame (dynamixel_wire)
    read:  ONE other transaction: the next Protocol 1.0 round-robin read (its
           voltage and temperature ride along about once a second), or once a
           second the 2.0 servos' health by one sync read, or a re-read of a servo
           whose last reply was missing; plus one sync read of the 2.0 servos'
           positions if asked for. `request` chooses them and sends the first
           before the toes are read; `read` takes the replies

The servo facts are the catalogue's (`polypod.boards.servos`), what the registers
mean is `dynamixel_table`'s, the port and its transactions `dynamixel_port`'s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from polypod.boards.servos import MODELS, POSITION_MODE, ServoModel, product
from polypod.hal.dynamixel_port import DxlPort, latency_timer_ms, latency_timer_path, open_port
from polypod.hal.dynamixel_scan import answer, duplicate_text, pings_only_text, recheck
from polypod.hal.dynamixel_table import (AX_HW_BITS, XL_ALERT, decode_status, error_names, health_span,
                                         joint_to_ticks, judge, signed32, ticks_to_joint, voltage_span)
from polypod.hal.dynamixel_wire import GoalFrame
from polypod.hal.interfaces import HalConfigError, HalFault

STATUS_RETURN_ALL = 2    # every instruction answered: configuration writes are confirmed
# (the loop's sync writes are broadcasts and never answered, whatever the level)
HEALTH_PERIOD_S = 1.0    # voltage, temperature and error bits of every servo about this often
# A Protocol 2.0 servo's Bus Watchdog stops it by itself when no packet has come for it
# this long (a crashed or frozen computer): 20 loop periods, and at least 1 s, longer than
# the half-second stall on which the loop stops the robot itself (firmware.runtime,
# MAX_STALL_S), so a pause the loop rides through never freezes a joint behind its back;
# at most its 127 x 20 ms. Armed once torque is on, disarmed before torque goes off.
BUS_WATCHDOG_PERIODS = 20
BUS_WATCHDOG_MIN_S = 1.0
BUS_WATCHDOG_UNIT_S = 0.020


def bus_watchdog_units(period_s: float) -> int:
    """The Bus Watchdog value for a loop period, in 20 ms units: 50..127 (1..2.54 s)."""
    seconds = max(BUS_WATCHDOG_MIN_S, BUS_WATCHDOG_PERIODS * period_s)
    return min(127, math.ceil(seconds / BUS_WATCHDOG_UNIT_S - 1e-9))


def xl_read_period_s(bus_cfg) -> float:
    """How often the XL430s are read when their positions are not read every tick:
    twice within the bus's error budget, so a servo silent past it is always seen."""
    return min(HEALTH_PERIOD_S, bus_cfg.error_budget_s / 2)


def configure_servo(port: DxlPort, joint, where: str) -> None:
    """The board's settings into one servo, one confirmed register write at a time
    (the backend's configure, and `polypod calibrate setup`)."""
    m = MODELS[joint.model]
    p = m.protocol
    lo, _ = joint_to_ticks(joint, joint.min_rad)
    hi, _ = joint_to_ticks(joint, joint.max_rad)
    lo, hi = min(lo, hi), max(lo, hi)
    # the status return level first: a servo left at 0 or 1 answers no write, so this one
    # is checked by reading it back (RAM on the XL430, and the AX-12A has no EEPROM lock)
    level = m.role("status_return").addr
    if not port.write(joint.id, p, level, 1, STATUS_RETURN_ALL, retries=1) and \
            port.read(joint.id, p, level, 1, retries=1) != STATUS_RETURN_ALL:
        _refused(port, joint, where, "status return level 2")
    steps = [("torque off", "torque_enable", 0),   # before EEPROM: 2.0 locks it while torque is on
             ("return delay 0", "return_delay", 0)]
    if p == 2:
        # a Bus Watchdog left armed (or fired) by a run that ended without disarming it
        # would stop the servo, or refuse its goals, while a tool talks to it by hand
        steps += [("bus watchdog off", "bus_watchdog", 0)] if m.role("bus_watchdog") else []
        # the board is the one source of direction and offset: nothing servo-side may shift them
        steps += [("position mode", "operating_mode", POSITION_MODE), ("drive mode", "drive_mode", 0),
                  ("homing offset 0", "homing_offset", 0), ("profile acceleration 0", "profile_acceleration", 0)]
    # angle limits from the board (AX: also keeps it out of wheel mode, both 0)
    steps += [("min angle limit", "min_limit", lo), ("max angle limit", "max_limit", hi),
              # speed 0 = no servo-side profile (1.0: full speed; 2.0: infinite profile
              # velocity): the firmware streams the trajectory at the loop rate
              ("speed", "speed_limit", 0)]
    for what, role, value in steps:
        it = m.role(role)
        if not port.write(joint.id, p, it.addr, it.size, value, retries=1):
            _refused(port, joint, where, what)


def _refused(port: DxlPort, joint, where: str, what: str) -> None:
    why = "no reply" if port.last_result != 0 else f"status error 0x{port.last_error:02X}"
    raise HalConfigError(f"{where}: {joint.name} (ID {joint.id}) refused {what} ({why}): power-cycle it "
                         "and check its firmware with Dynamixel Wizard")


@dataclass
class _Servo:
    index: int            # in board joint order
    joint: object
    model: ServoModel
    bus: str
    failing_since: float | None = None
    heard_t: float | None = None         # its last valid reply: a silence is measured from there
    faulted: bool = False
    health_t: float = -math.inf
    voltage_v: float | None = None
    temperature_c: float | None = None
    errors: tuple[str, ...] = ()
    hw_bits: int = 0      # AX: status error bits; XL: hardware error status (-1: alert, cause unread)
    dropped: int = 0
    clamping: bool = False

    def __post_init__(self):
        self.present_addr = self.model.role("present").addr    # read every few ticks: looked up once

    @property
    def name(self) -> str:
        return self.joint.name

    @property
    def id(self) -> int:
        return self.joint.id


@dataclass
class _Bus:
    cfg: object
    servos: list[_Servo]
    port: DxlPort | None = None
    ax: list[_Servo] = field(default_factory=list)
    xl: list[_Servo] = field(default_factory=list)
    frame: GoalFrame | None = None                      # the tick's sync writes, filled in place
    plan: list = field(default_factory=list)            # [(servo, offset in frame, lo, hi, base, scale, top)]
    next_ax: int = 0
    xl_health_t: float = -math.inf
    failing_since: float | None = None
    reads: list | None = None                           # this tick's reads, when `request` chose them


class DynamixelJoints:
    """The `Joints` part of the hardware HAL: every Dynamixel bus of a board."""

    def __init__(self, board, clock, emit, sync_read_xl: bool = False, sysfs_root: str = "/sys",
                 read_allowance_ms: dict[str, float] | None = None):
        """`read_allowance_ms`: per bus, how long a tick's reads may take (hal.budget);
        without it, each reply is awaited for its own timeout only."""
        self.board, self.clock, self.emit = board, clock, emit
        self.sync_read_xl = sync_read_xl
        self.sysfs_root = sysfs_root
        self.policy = board.safety.on_servo_error
        self.min_voltage_v = board.safety.min_voltage_v
        self.servos = [_Servo(k, j, MODELS[j.model], j.bus) for k, j in enumerate(board.joints)]
        self.buses: list[_Bus] = []
        for cfg in board.buses:
            mine = [s for s in self.servos if s.bus == cfg.name]
            if mine:
                self.buses.append(_Bus(cfg, mine, ax=[s for s in mine if s.model.protocol == 1],
                                       xl=[s for s in mine if s.model.protocol == 2]))
        self.read_allowance_ms = read_allowance_ms or {}
        self.counters = {"clamps": 0, "dropped_replies": 0, "late_replies": 0, "retries": 0, "servo_errors": 0,
                         "transactions": 0}
        self.clamps_by_joint = {j.name: 0 for j in board.joints}
        self._out: list[float | None] = [None] * len(self.servos)
        self._pose: list[float] | None = None
        self._now: float | None = None    # the time `request` chose this tick's reads at

    # ---------------------------------------------------------- lifecycle
    def configure(self) -> None:
        try:
            for bus in self.buses:
                self._configure_bus(bus)
        except BaseException:
            self.close()
            raise

    def _configure_bus(self, bus: _Bus) -> None:
        cfg = bus.cfg
        bus.port = port = open_port(cfg.device, cfg.baud, cfg.latency_ms, cfg.name)
        lat = latency_timer_ms(cfg.device, self.sysfs_root)
        if lat is not None and lat > 1:
            path = latency_timer_path(cfg.device, self.sysfs_root)
            self.emit("warning", bus=cfg.name, message=f"{cfg.device}: USB latency timer is {lat} ms (each reply "
                      f"waits up to that long); set it to 1 ms: echo 1 | sudo tee {path} (or the udev rule in the "
                      "README)")
        answered, missing, wrong, twins, mute = [], [], [], [], []
        for s in bus.servos:
            model, duplicate = answer(port, s.id, s.model.protocol, attempts=2)
            if model is None and not duplicate:
                model, pings_only = recheck(port, s.id, s.model.protocol)
                if pings_only:
                    mute.append(s)
                    continue
            if duplicate:
                twins.append(s)
            elif model is None:
                missing.append(s)
            else:
                answered.append(s)
                if model != s.model.number:
                    wrong.append((s, model))
        where = f"bus {cfg.name} ({cfg.device} at {cfg.baud} baud)"
        if twins:
            raise HalConfigError(f"{where}: " + "; ".join(f"{s.name}: {duplicate_text(s.id)}" for s in twins)
                                 + ": connect one servo at a time and renumber (polypod calibrate set-id)")
        if mute:
            raise HalConfigError(f"{where}: " + "; ".join(f"{s.name}: {pings_only_text(s.id, cfg.device)}"
                                                          for s in mute))
        if missing:
            raise HalConfigError(
                f"{where}: no answer from " + ", ".join(f"ID {s.id} ({s.name})" for s in missing)
                + "; answered: " + (", ".join(str(s.id) for s in answered) or "none")
                + ": check power, cables, IDs and baud (polypod doctor scans them)")
        if wrong:
            raise HalConfigError(f"{where}: " + "; ".join(
                f"{s.name} (ID {s.id}) is a {product(m)} but the board says {s.joint.model} "
                f"({product(s.model.number)})" for s, m in wrong)
                + ": fix joints.<name>.model in the board or fit the right servo")
        for s in bus.servos:
            configure_servo(port, s.joint, where)
        port.port.return_delay_ms = 0.0   # every servo now answers at once
        self._build_plan(bus)

    def _build_plan(self, bus: _Bus) -> None:
        """The bus's goal frame (a sync write per protocol) and where each servo's bytes go."""
        groups = [(p, g) for p, g in ((1, bus.ax), (2, bus.xl)) if g]
        goal = {p: g[0].model.role("goal") for p, g in groups}
        try:
            bus.frame = GoalFrame([(p, goal[p].addr, goal[p].size, [s.id for s in g]) for p, g in groups])
        except ValueError as e:
            raise HalConfigError(f"bus {bus.cfg.name}: {e}: split its servos over two buses") from None
        bus.plan = []
        for protocol, group in groups:
            for k, s in enumerate(group):
                m, j = s.model, s.joint
                scale = j.orientation * m.ticks_per_rad
                base = m.centre_ticks + scale * j.offset_rad + 0.5   # + 0.5: int() below rounds
                bus.plan.append((s, bus.frame.slot[protocol, k], j.min_rad, j.max_rad, base, scale, m.max_ticks))

    def activate(self) -> None:
        """Goal = present position, then torque on: the servos hold still until the
        firmware's start-up ramp moves them. The next read() returns the whole pose."""
        pose = [0.0] * len(self.servos)
        for bus in self.buses:
            port = bus.port
            ticks = self._read_all_positions(bus)
            for s in bus.servos:
                t = ticks[s.id]
                angle = ticks_to_joint(s.joint, t)
                margin = math.radians(2.0)
                if not s.joint.min_rad - margin <= angle <= s.joint.max_rad + margin:
                    raise HalFault(f"{s.name} is at {math.degrees(angle):.1f} deg, outside its limits "
                                   f"{math.degrees(s.joint.min_rad):g}..{math.degrees(s.joint.max_rad):g} deg: "
                                   "move it into range by hand (torque is off) or fix its calibration", s.name)
                pose[s.index] = angle
            goals = list(pose)
            self._write_bus(bus, goals, count=False)
            for s in bus.servos:
                p = s.model.protocol
                if not port.write(s.id, p, s.model.role("torque_enable").addr, 1, 1, retries=1):
                    raise HalFault(f"{s.name} (ID {s.id} on {bus.cfg.device}) did not take torque on "
                                   f"(status 0x{port.last_error:02X}): check it for a hardware error", s.name)
            self._bus_watchdog(bus, bus_watchdog_units(self.board.loop.period_s))
        self._pose = pose

    def _bus_watchdog(self, bus: _Bus, units: int) -> None:
        """Every 2.0 servo's Bus Watchdog, by one sync write (0: off, and clears one that fired)."""
        group = [s for s in bus.xl if s.model.role("bus_watchdog")]
        if group:
            params = [b for s in group for b in (s.id, units)]
            bus.port.sync_write(2, group[0].model.role("bus_watchdog").addr, 1, params)

    def _read_all_positions(self, bus: _Bus) -> dict[int, int]:
        port, out = bus.port, {}
        if bus.xl:
            present = bus.xl[0].model.role("present")
            for i, (v, _e) in port.sync_read(present.addr, present.size, [s.id for s in bus.xl], retries=2).items():
                if v is not None:
                    out[i] = signed32(v)
        for s in bus.ax:
            present = s.model.role("present")
            v = port.read(s.id, 1, present.addr, present.size, retries=2)
            if v is not None:
                out[s.id] = v
        for s in bus.servos:
            if s.id not in out:
                raise HalFault(f"{s.name} (ID {s.id} on {bus.cfg.device}) did not report its position at "
                               "activation: check its cable", s.name)
        return out

    def deactivate(self) -> None:
        """Torque off by one sync write per protocol: no reply to wait for, so it works
        after a fault and with servos that are silent. Never raises."""
        for bus in self.buses:
            if bus.port is None:
                continue
            for protocol, group in ((1, bus.ax), (2, bus.xl)):
                if not group:
                    continue
                params = []
                for s in group:
                    params += [s.id, 0]
                try:
                    if protocol == 2:
                        self._bus_watchdog(bus, 0)       # before torque off: nothing stops a tool later
                    bus.port.sync_write(protocol, group[0].model.role("torque_enable").addr, 1, params)
                except Exception as e:  # a dead port must not stop the others from being switched off
                    self.emit("error", bus=bus.cfg.name, message=f"torque off failed on {bus.cfg.device}: {e}")

    def close(self) -> None:
        for bus in self.buses:
            if bus.port is not None:
                bus.port.close()
                bus.port = None

    # ---------------------------------------------------------- per tick
    def write(self, goals_rad) -> None:
        for bus in self.buses:
            self._write_bus(bus, goals_rad)

    def _write_bus(self, bus: _Bus, goals, count: bool = True) -> None:
        if bus.port is None:
            raise HalFault(f"bus {bus.cfg.name} ({bus.cfg.device}) is not open: configure first", bus.cfg.name)
        buf = bus.frame.buf
        for s, off, lo, hi, base, scale, top in bus.plan:
            a = goals[s.index]
            if not lo <= a <= hi:
                if a != a:
                    raise HalFault(f"{s.name}: goal is not a number (firmware bug)", s.name)
                a = lo if a < lo else hi
                if count:
                    self._clamped(s)
            elif s.clamping:
                s.clamping = False
            t = int(base + scale * a)
            t = 0 if t < 0 else top if t > top else t
            buf[off] = t & 0xFF
            buf[off + 1] = t >> 8    # the upper bytes of a 2.0 goal (0..4095) stay 0
        try:
            ok = bus.port.write_frame(bus.frame)
        except OSError as e:          # serial.SerialException is an OSError
            raise HalFault(f"bus {bus.cfg.name} ({bus.cfg.device}): write failed ({e}): check the USB "
                           "adapter and its cable", bus.cfg.name) from None
        self.counters["transactions"] += len(bus.frame.packets)
        self._bus_result(bus, ok)

    def _clamped(self, s: _Servo) -> None:
        self.counters["clamps"] += 1
        self.clamps_by_joint[s.name] += 1
        if not s.clamping:
            s.clamping = True
            self.emit("clamp", joint=s.name, message=f"{s.name}: goal outside its limits, clamped")

    def _bus_result(self, bus: _Bus, ok: bool) -> None:
        now = self.clock.now_s()
        if ok:
            bus.failing_since = None
            return
        if bus.failing_since is None:
            bus.failing_since = now
        elif now - bus.failing_since >= bus.cfg.error_budget_s:
            raise HalFault(f"bus {bus.cfg.name} ({bus.cfg.device}): sync writes failing for "
                           f"{now - bus.failing_since:.2f} s: check the USB adapter", bus.cfg.name)

    def request(self) -> None:
        """Choose this tick's reads and send each bus's first one ahead: its replies travel
        while the toe sensors are read (HardwareHal.read), and `read` takes them."""
        if self._pose is not None:
            return
        self._now = now = self.clock.now_s()
        for bus in self.buses:
            if bus.port is None:
                continue
            bus.port.await_replies_for(self.read_allowance_ms.get(bus.cfg.name))
            bus.reads = self._choose_reads(bus, now)
            if not bus.reads:
                continue
            kind, *what = bus.reads[0]
            if kind == "ax":
                bus.port.ask(what[0].id, *self._ax_span(what[0], now)[1:])
            elif what[0]:
                group, positions, health = what
                bus.port.ask_sync(*self._xl_span(group[0].model, positions, health), [s.id for s in group])

    def read(self) -> list[float | None]:
        """Present angles read this tick (None elsewhere); after activate, the whole pose."""
        if self._pose is not None:
            pose, self._pose = self._pose, None
            return list(pose)
        out = self._out
        for k in range(len(out)):
            out[k] = None
        now, self._now = (self.clock.now_s() if self._now is None else self._now), None
        for bus in self.buses:
            port = bus.port
            if port is None:
                continue
            # a reply late from the tty layer under load is still taken, within the
            # bus time the tick reserves for this bus's reads (from the request sent ahead)
            late = port.late_replies
            reads, bus.reads = bus.reads, None
            if reads is None:
                port.await_replies_for(self.read_allowance_ms.get(bus.cfg.name))
                reads = self._choose_reads(bus, now)
            try:
                for kind, *what in reads:
                    if kind == "ax":
                        self._ax_read(bus, what[0], now, out)
                    else:
                        group, positions, health = what
                        self._xl_sync_read(bus, group, now, out, positions=positions, health=health)
            finally:
                port.await_replies_for(None)
                self.counters["late_replies"] += port.late_replies - late
        return list(out)

    def _choose_reads(self, bus: _Bus, now: float) -> list[tuple]:
        """The bus's reads this tick, in order: ("ax", servo) or ("xl", group, positions, health)."""
        reads = []
        if self.sync_read_xl and bus.xl:
            health = now - bus.xl_health_t >= HEALTH_PERIOD_S
            if health:
                bus.xl_health_t = now
            reads.append(("xl", [s for s in bus.xl if not s.faulted], True, health))
        # the one other transaction of this tick
        failing = [s for s in bus.servos if s.failing_since is not None and not s.faulted
                   and not (self.sync_read_xl and s.model.protocol == 2)]
        if failing:
            s = min(failing, key=lambda s: s.failing_since)
            self.counters["retries"] += 1
            reads.append(("ax", s) if s.model.protocol == 1 else ("xl", [s], False, True))
        elif bus.xl and not self.sync_read_xl and now - bus.xl_health_t >= xl_read_period_s(bus.cfg):
            bus.xl_health_t = now
            reads.append(("xl", [s for s in bus.xl if not s.faulted], False, True))
        else:
            n = len(bus.ax)
            for _ in range(n):                  # round-robin: each AX every n ticks
                s = bus.ax[bus.next_ax]
                bus.next_ax = (bus.next_ax + 1) % n
                if not s.faulted:
                    reads.append(("ax", s))
                    break
        return reads

    @staticmethod
    def _ax_span(s: _Servo, now: float) -> tuple[bool, int, int]:
        """(health due, address, size) of a 1.0 servo's read: its position, and about once
        a health period its voltage and temperature along."""
        if now - s.health_t >= HEALTH_PERIOD_S:
            return (True, *health_span(s.model))
        return False, s.present_addr, s.model.position_size

    @staticmethod
    def _xl_span(m: ServoModel, positions: bool, health: bool) -> tuple[int, int]:
        """(address, size) of a 2.0 sync read (the family shares these addresses)."""
        if positions and health:
            return health_span(m)
        if positions:
            return m.role("present").addr, m.position_size
        return voltage_span(m)

    def _ax_read(self, bus: _Bus, s: _Servo, now: float, out: list) -> None:
        health, addr, size = self._ax_span(s, now)
        value, error = bus.port.read_status(s.id, 1, addr, size)
        self.counters["transactions"] += 1
        if value is None:
            self._failed(bus, s, now, error)
            return
        self._answered(s, now)
        ticks, volt, temp = decode_status(s.model, addr, size, value)
        out[s.index] = ticks_to_joint(s.joint, ticks)
        s.hw_bits = error & AX_HW_BITS
        if health:
            s.health_t = now
            s.voltage_v, s.temperature_c = volt, temp
        self._judge(s, error_names(1, error))

    def _xl_sync_read(self, bus: _Bus, group: list[_Servo], now: float, out: list, positions: bool,
                      health: bool) -> None:
        if not group:
            return
        addr, size = self._xl_span(group[0].model, positions, health)
        got = bus.port.sync_read(addr, size, [s.id for s in group])
        self.counters["transactions"] += 1
        for s in group:
            value, error = got.get(s.id, (None, None))
            if value is None:
                self._failed(bus, s, now, error)
                continue
            self._answered(s, now)
            ticks, volt, temp = decode_status(s.model, addr, size, value)
            if positions:
                out[s.index] = ticks_to_joint(s.joint, ticks)
            if health:
                s.health_t = now
                s.voltage_v, s.temperature_c = volt, temp
            if error & XL_ALERT:
                if s.hw_bits <= 0 or health:   # read the cause once, then once per health period
                    bits = bus.port.read(s.id, 2, s.model.role("hardware_error").addr, 1)
                    self.counters["transactions"] += 1
                    s.hw_bits = bits if bits is not None else (s.hw_bits or -1)
            else:
                s.hw_bits = 0
            self._judge(s, error_names(2, error, s.hw_bits))

    def _answered(self, s: _Servo, now: float) -> None:
        s.failing_since = None
        s.heard_t = now

    def _failed(self, bus: _Bus, s: _Servo, now: float, error) -> None:
        """A missing or unusable reply: ride through until the servo's error budget runs out."""
        s.dropped += 1
        self.counters["dropped_replies"] += 1
        if s.failing_since is None:
            # silent since its last valid reply, not since this read: a servo read every
            # few ticks may have been silent for most of that already
            s.failing_since = now if s.heard_t is None else s.heard_t
            why = "no reply" if error is None else f"bad status 0x{error:02X}"
            self.emit("dropped_reply", joint=s.name, id=s.id, bus=bus.cfg.name, message=f"{s.name}: {why}")
        if now - s.failing_since >= bus.cfg.error_budget_s:
            s.faulted = True
            raise HalFault(f"{s.name} (ID {s.id} on {bus.cfg.device}) has not answered for "
                           f"{now - s.failing_since:.2f} s (budget {bus.cfg.error_budget_s:g} s): check its cable "
                           "and power", s.name)

    def _judge(self, s: _Servo, names: list[str]) -> None:
        """Hardware errors and low input voltage, per the board's policy (stop | log)."""
        errors = tuple(judge(names, s.voltage_v, self.min_voltage_v))
        if errors == s.errors:
            return
        s.errors = errors
        if not errors:
            self.emit("servo_ok", joint=s.name, id=s.id, message=f"{s.name}: error cleared")
            return
        self.counters["servo_errors"] += 1
        what = ", ".join(errors)
        self.emit("servo_error", joint=s.name, id=s.id, errors=list(errors), policy=self.policy,
                  message=f"{s.name} (ID {s.id}): {what}")
        if self.policy == "stop":
            raise HalFault(f"{s.name} (ID {s.id}): {what} (safety.on_servo_error = stop): let it cool, check "
                           "its load and supply, then power-cycle it", s.name)

    # ---------------------------------------------------------- telemetry
    def health(self) -> dict:
        return {
            "servos": {s.name: {"id": s.id, "voltage_v": s.voltage_v, "temperature_c": s.temperature_c,
                                "errors": list(s.errors), "error_bits": s.hw_bits, "dropped_replies": s.dropped}
                       for s in self.servos},
            "counters": dict(self.counters),
            "clamps_by_joint": {k: v for k, v in self.clamps_by_joint.items() if v},
        }
