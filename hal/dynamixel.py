"""Dynamixel backend over dynamixel-sdk: AX-12A (Protocol 1.0), XL430 and 2XL430 (2.0).

A bus is a serial device path (USB adapter, UART, pseudo-terminal) and a baud. One
port carries both protocols, one transaction at a time. Per tick and bus:

    write: ONE sync write per protocol (goal positions), no reply
    read:  ONE other transaction: the next AX-12A round-robin (its voltage and
           temperature ride along about once a second), or once a second the
           XL430s' health by one sync read, or a re-read of a servo whose last
           reply was missing; plus one sync read of XL430 positions if asked for

Packets are built by the SDK; this module chooses what to send. Where the SDK's
defaults are wrong for a fixed-rate loop it is steered (timeouts), and its known
pitfalls are stepped around (hardware.md, "Pitfalls"). dynamixel_sdk and serial are
imported inside functions so the simulator runs on any machine.
"""
from __future__ import annotations

import errno
import math
import os
import select
from dataclasses import dataclass, field
from pathlib import Path

from polypod.hal.interfaces import HalConfigError, HalFault

# ------------------------------------------------------------------ control tables (e-manual)
# AX-12A, Protocol 1.0
AX_MODEL_NUMBER, AX_ID, AX_BAUD, AX_RETURN_DELAY = 0, 3, 4, 5
AX_CW_LIMIT, AX_CCW_LIMIT, AX_STATUS_RETURN = 6, 8, 16
AX_TORQUE_ENABLE, AX_GOAL_POSITION, AX_MOVING_SPEED = 24, 30, 32
AX_PRESENT_POSITION, AX_PRESENT_VOLTAGE, AX_PRESENT_TEMPERATURE = 36, 42, 43
# status error bits
AX_ERR_VOLTAGE, AX_ERR_ANGLE, AX_ERR_OVERHEAT, AX_ERR_RANGE = 0x01, 0x02, 0x04, 0x08
AX_ERR_CHECKSUM, AX_ERR_OVERLOAD, AX_ERR_INSTRUCTION = 0x10, 0x20, 0x40

# XL430-W250 and 2XL430-W250, Protocol 2.0
XL_MODEL_NUMBER, XL_ID, XL_BAUD, XL_RETURN_DELAY, XL_DRIVE_MODE, XL_OPERATING_MODE = 0, 7, 8, 9, 10, 11
XL_PROTOCOL_TYPE, XL_HOMING_OFFSET, XL_MAX_POSITION_LIMIT, XL_MIN_POSITION_LIMIT = 13, 20, 48, 52
XL_TORQUE_ENABLE, XL_STATUS_RETURN, XL_HARDWARE_ERROR = 64, 68, 70
XL_PROFILE_ACCELERATION, XL_PROFILE_VELOCITY, XL_GOAL_POSITION = 108, 112, 116
XL_PRESENT_POSITION, XL_PRESENT_VOLTAGE, XL_PRESENT_TEMPERATURE = 132, 144, 146
XL_POSITION_MODE = 3
XL_ALERT = 0x80          # status error bit 7: read XL_HARDWARE_ERROR
XL_ERRNUM_MASK = 0x7F    # status error number (result fail, CRC, access, ...)
XL_HW_VOLTAGE, XL_HW_OVERHEAT, XL_HW_ENCODER, XL_HW_SHOCK, XL_HW_OVERLOAD = 0x01, 0x04, 0x08, 0x10, 0x20

RETURN_DELAY_MAX_MS = 0.508  # register maximum 254 x 2 us: what an unconfigured servo may wait
STATUS_RETURN_ALL = 2    # every instruction answered: configuration writes are confirmed
# (the loop's sync writes are broadcasts and never answered, whatever the level)
HEALTH_PERIOD_S = 1.0    # voltage, temperature and error bits of every servo about this often


@dataclass(frozen=True)
class ServoModel:
    name: str
    number: int
    protocol: int
    ticks_per_deg: float
    centre_ticks: int
    max_ticks: int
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


_AX = dict(protocol=1, ticks_per_deg=1023 / 300, centre_ticks=512, max_ticks=1023, id_addr=AX_ID,
           baud_addr=AX_BAUD, return_delay_addr=AX_RETURN_DELAY, status_return_addr=AX_STATUS_RETURN,
           torque_enable_addr=AX_TORQUE_ENABLE, goal_addr=AX_GOAL_POSITION, position_size=2,
           present_addr=AX_PRESENT_POSITION, voltage_addr=AX_PRESENT_VOLTAGE, voltage_size=1,
           temperature_addr=AX_PRESENT_TEMPERATURE, min_limit_addr=AX_CW_LIMIT, max_limit_addr=AX_CCW_LIMIT,
           limit_size=2, speed_addr=AX_MOVING_SPEED, speed_size=2, hardware_error_addr=None)
_XL = dict(protocol=2, ticks_per_deg=4095 / 360, centre_ticks=2048, max_ticks=4095, id_addr=XL_ID,
           baud_addr=XL_BAUD, return_delay_addr=XL_RETURN_DELAY, status_return_addr=XL_STATUS_RETURN,
           torque_enable_addr=XL_TORQUE_ENABLE, goal_addr=XL_GOAL_POSITION, position_size=4,
           present_addr=XL_PRESENT_POSITION, voltage_addr=XL_PRESENT_VOLTAGE, voltage_size=2,
           temperature_addr=XL_PRESENT_TEMPERATURE, min_limit_addr=XL_MIN_POSITION_LIMIT,
           max_limit_addr=XL_MAX_POSITION_LIMIT, limit_size=4, speed_addr=XL_PROFILE_VELOCITY, speed_size=4,
           hardware_error_addr=XL_HARDWARE_ERROR)
MODELS: dict[str, ServoModel] = {
    "ax12a": ServoModel("ax12a", 12, **_AX),
    "xl430": ServoModel("xl430", 1060, **_XL),
    "2xl430": ServoModel("2xl430", 1090, **_XL),
}
MODEL_BY_NUMBER = {m.number: m.name for m in MODELS.values()}
PRODUCT_NAMES = {"ax12a": "AX-12A", "xl430": "XL430-W250", "2xl430": "2XL430-W250"}

# Register codes of the baud rates the SDK can set (AX: 2 Mbps / (v + 1), rounded in the e-manual)
AX_BAUD_CODES = {1_000_000: 1, 500_000: 3, 400_000: 4, 250_000: 7, 200_000: 9, 115_200: 16, 57_600: 34,
                 19_200: 103, 9_600: 207}
XL_BAUD_CODES = {9_600: 0, 57_600: 1, 115_200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5, 4_000_000: 6}


def product(model_number: int | None) -> str:
    name = MODEL_BY_NUMBER.get(model_number or -1)
    return f"{PRODUCT_NAMES[name]} (model {model_number})" if name else f"model {model_number}"


# ------------------------------------------------------------------ angles <-> ticks
def joint_to_ticks(joint, angle_rad: float) -> tuple[int, bool]:
    """Goal ticks of a joint angle, clamped to the joint's limits: (ticks, clamped).

    servo angle = centre + orientation x (joint angle + calibrated offset)."""
    m = MODELS[joint.model]
    clamped = False
    if angle_rad < joint.min_rad:
        angle_rad, clamped = joint.min_rad, True
    elif angle_rad > joint.max_rad:
        angle_rad, clamped = joint.max_rad, True
    ticks = math.floor(m.centre_ticks + joint.orientation * (angle_rad + joint.offset_rad) * m.ticks_per_rad + 0.5)
    return min(m.max_ticks, max(0, ticks)), clamped


def ticks_to_joint(joint, ticks: int) -> float:
    m = MODELS[joint.model]
    return joint.orientation * (ticks - m.centre_ticks) / m.ticks_per_rad - joint.offset_rad


def signed32(value: int) -> int:
    """XL430 present position is signed 32-bit; the SDK hands it back unsigned."""
    return value - (1 << 32) if value >= 1 << 31 else value


# ------------------------------------------------------------------ the port
def latency_timer_path(device: str, sysfs_root: str = "/sys") -> Path | None:
    """The FTDI latency timer file of a ttyUSB device, where the system exposes it."""
    names = {os.path.basename(device), os.path.basename(os.path.realpath(device))}
    for name in sorted(names):
        path = Path(sysfs_root) / "bus" / "usb-serial" / "devices" / name / "latency_timer"
        if name.startswith("ttyUSB") and path.is_file():
            return path
    return None


def latency_timer_ms(device: str, sysfs_root: str = "/sys") -> int | None:
    path = latency_timer_path(device, sysfs_root)
    try:
        return int(path.read_text().strip()) if path else None
    except (OSError, ValueError):
        return None


_PORT_CLASS = None


def _port_class():
    """PortHandler whose packet timeouts come from the baud and the bus's latency
    allowance, not the SDK's 2 x 16 ms + 2 ms, and which counts what it sends."""
    global _PORT_CLASS
    if _PORT_CLASS is None:
        from dynamixel_sdk import PortHandler

        class TimedPortHandler(PortHandler):
            latency_ms = 1.0
            return_delay_ms = RETURN_DELAY_MAX_MS   # until configure has set every return delay to 0
            fixed_timeout_ms: float | None = None
            bytes_written = 0
            packets_written = 0

            def setPacketTimeout(self, packet_length):
                # packet_length = the reply's bytes; the request is of the same order, so
                # twice the reply's wire time, plus the allowance for USB latency and scheduling
                self.packet_start_time = self.getCurrentTime()
                if self.fixed_timeout_ms is not None:
                    self.packet_timeout = self.fixed_timeout_ms
                else:
                    self.packet_timeout = (2.0 * self.tx_time_per_byte * packet_length + self.return_delay_ms
                                           + self.latency_ms)

            def readPort(self, length):
                # The SDK polls this in a tight loop until its deadline. Waiting in
                # select() for the first byte instead frees the core (and the GIL)
                # while the reply is on its way; the deadline is unchanged.
                data = self.ser.read(length)
                if not data and self.packet_timeout > 0:
                    left_ms = self.packet_timeout - self.getTimeSinceStart()
                    if left_ms > 0:
                        select.select([self.ser.fileno()], [], [], min(left_ms, 100.0) / 1e3)
                        data = self.ser.read(length)
                return data

            tx_only = False

            def clearPort(self):
                # the SDK flushes the input before every packet; a broadcast that waits
                # for no reply has nothing to protect (the next read flushes anyway)
                if not self.tx_only:
                    self.ser.reset_input_buffer()

            def writePort(self, packet):
                n = self.ser.write(packet)
                self.bytes_written += n or 0
                self.packets_written += 1
                return n

        _PORT_CLASS = TimedPortHandler
    return _PORT_CLASS


def _needs_stuffing(seq) -> bool:
    """True if FF FF FD occurs: the SDK 4.1.0 would send such a 2.0 packet unstuffed."""
    return any(seq[i] == 0xFF and seq[i + 1] == 0xFF and seq[i + 2] == 0xFD for i in range(len(seq) - 2))


def _le(value: int, size: int) -> list[int]:
    return [(value >> (8 * k)) & 0xFF for k in range(size)]


class DxlPort:
    """One serial port carrying Protocol 1.0 and 2.0 transactions, one at a time."""

    def __init__(self, port, device: str, baud: int, latency_ms: float):
        from dynamixel_sdk import PacketHandler
        self.port = port
        self.device = device
        self.baud = baud
        self.latency_ms = latency_ms
        self.ph = {1: PacketHandler(1.0), 2: PacketHandler(2.0)}
        self.last_result = 0
        self.last_error = 0

    # ---- introspection for counters and benchmarks
    @property
    def bytes_written(self) -> int:
        return self.port.bytes_written

    @property
    def packets_written(self) -> int:
        return self.port.packets_written

    def set_baud(self, baud: int) -> None:
        if self.port.getCFlagBaud(baud) <= 0:
            raise HalConfigError(f"{self.device}: dynamixel-sdk cannot set {baud} baud; use 57600, 115200, "
                                 "1000000, 2000000, 3000000 or 4000000")
        if not self.port.setBaudRate(baud):
            raise HalConfigError(f"{self.device}: could not set {baud} baud")
        self.baud = baud

    def set_timeout_ms(self, ms: float | None) -> None:
        """A fixed reply timeout (e.g. for a slow scan); None: from the baud and latency."""
        self.port.fixed_timeout_ms = ms

    def settle(self) -> None:
        """After a failed transaction: let a late reply arrive, then drop it, so an
        immediate retry cannot take it for its own answer."""
        import time
        time.sleep(max(0.002, 2e-3 * self.latency_ms))
        self.port.clearPort()

    def close(self) -> None:
        try:
            if self.port.is_open:
                self.port.closePort()
        except OSError:
            pass

    # ---- transactions
    def ping(self, dxl_id: int, protocol: int) -> int | None:
        """Model number, or None if nothing answered."""
        try:
            model, result, error = self.ph[protocol].ping(self.port, dxl_id)
        except IndexError:
            # a late reply to an earlier instruction of this ID taken as the answer: the
            # SDK then indexes data that is not there. Treat it as no answer.
            self.port.is_using = False
            self.last_result, self.last_error = -1, 0
            return None
        self.last_result, self.last_error = result, error
        return model if result == 0 else None

    def broadcast_ping(self) -> dict[int, int]:
        """Protocol 2.0: {id: model number} of every 2.0 servo at this baud."""
        found, result = self.ph[2].broadcastPing(self.port)
        self.last_result = result
        return {i: v[0] for i, v in (found or {}).items()}

    def read_status(self, dxl_id: int, protocol: int, addr: int, size: int) -> tuple[int | None, int | None]:
        """(value, status error byte); (None, None) when no valid reply came back.

        An error reply carries no data: 2.0 readTxRx then hands back the CRC as data
        (hardware.md), so the value is trusted only when the error allows it."""
        data, result, error = self.ph[protocol].readTxRx(self.port, dxl_id, addr, size)
        self.last_result, self.last_error = result, error
        if result != 0:
            return None, None
        bad = (AX_ERR_RANGE | AX_ERR_CHECKSUM | AX_ERR_INSTRUCTION) if protocol == 1 else XL_ERRNUM_MASK
        if error & bad or len(data) != size:
            return None, error
        return int.from_bytes(bytes(data), "little"), error

    def read(self, dxl_id: int, protocol: int, addr: int, size: int) -> int | None:
        return self.read_status(dxl_id, protocol, addr, size)[0]

    def write_status(self, dxl_id: int, protocol: int, addr: int, size: int, value: int) -> int | None:
        """Write with reply: the status error byte, or None if no reply came back."""
        data = _le(value, size)
        if protocol == 2 and _needs_stuffing([0x03, addr & 0xFF, addr >> 8, *data]):
            raise ValueError(f"{self.device}: writing {value} to address {addr} of ID {dxl_id} needs byte "
                             "stuffing, which dynamixel-sdk 4.1.0 drops; choose another value")
        result, error = self.ph[protocol].writeTxRx(self.port, dxl_id, addr, size, data)
        self.last_result, self.last_error = result, error
        return error if result == 0 else None

    def write(self, dxl_id: int, protocol: int, addr: int, size: int, value: int) -> bool:
        error = self.write_status(dxl_id, protocol, addr, size, value)
        bad = (AX_ERR_RANGE | AX_ERR_CHECKSUM | AX_ERR_INSTRUCTION | AX_ERR_ANGLE) if protocol == 1 else XL_ERRNUM_MASK
        return error is not None and not error & bad

    def sync_write(self, protocol: int, addr: int, size: int, params: list[int]) -> bool:
        """One broadcast sync write of `params` ([id, data...] per servo); no reply."""
        self.port.tx_only = True
        try:
            result = self.ph[protocol].syncWriteTxOnly(self.port, addr, size, params, len(params))
        finally:
            self.port.tx_only = False
            self.port.is_using = False
        self.last_result = result
        return result == 0

    def sync_read(self, addr: int, size: int, ids: list[int]) -> dict[int, tuple[int | None, int]]:
        """Protocol 2.0: {id: (value or None, error)} for the IDs that answered.

        The replies are taken one status packet at a time and matched by ID, so a
        silent servo costs only itself (the SDK's GroupSyncRead stops at the first
        missing reply and drops the error bytes)."""
        from dynamixel_sdk.protocol2_packet_handler import PKT_ERROR, PKT_ID, PKT_LENGTH_H, PKT_LENGTH_L, PKT_PARAMETER0
        ph, port = self.ph[2], self.port
        out: dict[int, tuple[int | None, int]] = {}
        result = ph.syncReadTx(port, addr, size, list(ids), len(ids), False)
        self.last_result = result
        if result != 0:
            port.is_using = False
            return out
        wanted = set(ids)
        for _ in ids:
            # the port stays busy after syncReadTx until rxPacket: nothing else may go out here
            pkt, result = ph.rxPacket(port, False)
            if result != 0:
                break
            dxl_id, error = pkt[PKT_ID], pkt[PKT_ERROR]
            if dxl_id not in wanted:
                continue
            n_data = (pkt[PKT_LENGTH_L] | pkt[PKT_LENGTH_H] << 8) - 4
            if error & XL_ERRNUM_MASK or n_data != size:
                out[dxl_id] = (None, error)
            else:
                out[dxl_id] = (int.from_bytes(bytes(pkt[PKT_PARAMETER0 + 1:PKT_PARAMETER0 + 1 + size]), "little"),
                               error)
        port.is_using = False
        return out


def open_port(device: str, baud: int, latency_ms: float, bus_name: str = "") -> DxlPort:
    """Open a Dynamixel bus; misconfiguration is one HalConfigError line with the fix."""
    import fcntl
    import serial

    where = f"bus {bus_name} " if bus_name else ""
    key = f"buses.{bus_name}.device" if bus_name else "the bus device"
    if not os.path.exists(device):
        raise HalConfigError(f"{where}serial device {device} not found: plug in the adapter (ls /dev/ttyUSB* "
                             f"/dev/serial/by-id) or set {key} in the board")
    port = _port_class()(device)
    port.latency_ms = latency_ms
    if port.getCFlagBaud(baud) <= 0:
        raise HalConfigError(f"{where}{device}: dynamixel-sdk cannot set {baud} baud; use 57600, 115200, "
                             "1000000, 2000000, 3000000 or 4000000")
    port.baudrate = baud
    try:
        port.openPort()
    except (serial.SerialException, OSError) as e:
        code = getattr(e, "errno", None)
        if code == errno.EACCES or "Permission denied" in str(e):
            raise HalConfigError(f"{where}permission denied on {device}: add yourself to the dialout group "
                                 "(sudo usermod -aG dialout $USER, then log in again)") from None
        if code == errno.EBUSY or "busy" in str(e).lower():
            raise HalConfigError(f"{where}{device} is busy: another program holds it (find it with "
                                 f"fuser -v {device}) and stop it") from None
        if code == errno.ENOENT:
            raise HalConfigError(f"{where}serial device {device} not found: plug in the adapter or set {key} "
                                 "in the board") from None
        raise HalConfigError(f"{where}cannot open {device}: {e}; check the device path") from None
    try:
        # pyserial does not lock: make a second polypod (or a calibration tool) fail cleanly
        fcntl.flock(port.ser.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        port.closePort()
        raise HalConfigError(f"{where}{device} is busy: another program holds it (find it with "
                             f"fuser -v {device}) and stop it") from None
    return DxlPort(port, device, baud, latency_ms)


# ------------------------------------------------------------------ the backend
def _retry(port: DxlPort, attempt):
    """Start-up transactions get one retry (after the line settles)."""
    result = attempt()
    if not result:
        port.settle()
        result = attempt()
    return result


@dataclass
class _Servo:
    index: int            # in board joint order
    joint: object
    model: ServoModel
    bus: str
    failing_since: float | None = None
    faulted: bool = False
    health_t: float = -math.inf
    voltage_v: float | None = None
    temperature_c: float | None = None
    errors: tuple[str, ...] = ()
    hw_bits: int = 0      # AX: status error bits; XL: hardware error status (-1: alert, cause unread)
    dropped: int = 0
    clamping: bool = False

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
    params: dict = field(default_factory=dict)          # protocol -> sync write parameter list
    plan: dict = field(default_factory=dict)            # protocol -> [(servo, offset, lo, hi, base, scale, top)]
    next_ax: int = 0
    xl_health_t: float = -math.inf
    failing_since: float | None = None


AX_ERROR_NAMES = ((AX_ERR_OVERLOAD, "overload"), (AX_ERR_OVERHEAT, "overheat"), (AX_ERR_VOLTAGE, "input voltage"))
XL_ERROR_NAMES = ((XL_HW_OVERLOAD, "overload"), (XL_HW_OVERHEAT, "overheat"), (XL_HW_VOLTAGE, "input voltage"),
                  (XL_HW_ENCODER, "encoder"), (XL_HW_SHOCK, "electrical shock"))
AX_HEALTH_SIZE = AX_PRESENT_TEMPERATURE + 1 - AX_PRESENT_POSITION      # 36..43: position, speed, load, V, T
XL_HEALTH_SIZE = XL_PRESENT_TEMPERATURE + 1 - XL_PRESENT_VOLTAGE       # 144..146: voltage, temperature
XL_POS_HEALTH_SIZE = XL_PRESENT_TEMPERATURE + 1 - XL_PRESENT_POSITION  # 132..146 in one sync read


class DynamixelJoints:
    """The `Joints` part of the hardware HAL: every Dynamixel bus of a board."""

    def __init__(self, board, clock, emit, sync_read_xl: bool = False, sysfs_root: str = "/sys"):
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
        self.counters = {"clamps": 0, "dropped_replies": 0, "retries": 0, "servo_errors": 0, "transactions": 0}
        self.clamps_by_joint = {j.name: 0 for j in board.joints}
        self._out: list[float | None] = [None] * len(self.servos)
        self._pose: list[float] | None = None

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
        answered, missing, wrong = [], [], []
        for s in bus.servos:
            model = _retry(port, lambda: port.ping(s.id, s.model.protocol))
            if model is None:
                missing.append(s)
            else:
                answered.append(s)
                if model != s.model.number:
                    wrong.append((s, model))
        where = f"bus {cfg.name} ({cfg.device} at {cfg.baud} baud)"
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
            self.configure_servo(port, s, where)
        port.port.return_delay_ms = 0.0   # every servo now answers at once
        self._build_plan(bus)

    def configure_servo(self, port: DxlPort, s: _Servo, where: str) -> None:
        m, p = s.model, s.model.protocol
        lo, _ = joint_to_ticks(s.joint, s.joint.min_rad)
        hi, _ = joint_to_ticks(s.joint, s.joint.max_rad)
        lo, hi = min(lo, hi), max(lo, hi)
        steps = [("torque off", m.torque_enable_addr, 1, 0),   # first: 2.0 EEPROM is locked while torque is on
                 ("return delay 0", m.return_delay_addr, 1, 0),
                 ("status return level", m.status_return_addr, 1, STATUS_RETURN_ALL)]
        if p == 2:
            # the board is the one source of direction and offset: nothing servo-side may shift them
            steps += [("position mode", XL_OPERATING_MODE, 1, XL_POSITION_MODE),
                      ("drive mode", XL_DRIVE_MODE, 1, 0),
                      ("homing offset 0", XL_HOMING_OFFSET, 4, 0),
                      ("profile acceleration 0", XL_PROFILE_ACCELERATION, 4, 0)]
        # angle limits from the board (AX: also keeps it out of wheel mode, both 0)
        steps += [("min angle limit", m.min_limit_addr, m.limit_size, lo),
                  ("max angle limit", m.max_limit_addr, m.limit_size, hi),
                  # speed 0 = no servo-side profile (AX: full speed; XL: infinite profile
                  # velocity): the firmware streams the trajectory at the loop rate
                  ("speed", m.speed_addr, m.speed_size, 0)]
        for what, addr, size, value in steps:
            if not _retry(port, lambda: port.write(s.id, p, addr, size, value)):
                err = port.last_error
                why = "no reply" if port.last_result != 0 else f"status error 0x{err:02X}"
                raise HalConfigError(f"{where}: {s.name} (ID {s.id}) refused {what} ({why}): power-cycle it "
                                     "and check its firmware with Dynamixel Wizard")

    def _build_plan(self, bus: _Bus) -> None:
        """Per protocol: the sync write parameter list and where each servo's bytes go."""
        for protocol, group in ((1, bus.ax), (2, bus.xl)):
            if not group:
                continue
            size = group[0].model.position_size
            params = [0] * (len(group) * (1 + size))
            plan = []
            for k, s in enumerate(group):
                off = k * (1 + size)
                params[off] = s.id
                m, j = s.model, s.joint
                scale = j.orientation * m.ticks_per_rad
                base = m.centre_ticks + scale * j.offset_rad + 0.5   # + 0.5: int() below rounds
                plan.append((s, off + 1, j.min_rad, j.max_rad, base, scale, m.max_ticks))
            bus.params[protocol] = params
            bus.plan[protocol] = plan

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
                if not _retry(port, lambda: port.write(s.id, p, s.model.torque_enable_addr, 1, 1)):
                    raise HalFault(f"{s.name} (ID {s.id} on {bus.cfg.device}) did not take torque on "
                                   f"(status 0x{port.last_error:02X}): check it for a hardware error", s.name)
        self._pose = pose

    def _read_all_positions(self, bus: _Bus) -> dict[int, int]:
        port, out = bus.port, {}
        if bus.xl:
            got = {}
            for _ in range(3):
                todo = [s.id for s in bus.xl if s.id not in got]
                if not todo:
                    break
                for i, (v, _e) in port.sync_read(XL_PRESENT_POSITION, 4, todo).items():
                    if v is not None:
                        got[i] = signed32(v)
            out.update(got)
        for s in bus.ax:
            for _ in range(3):
                v = port.read(s.id, 1, AX_PRESENT_POSITION, 2)
                if v is not None:
                    out[s.id] = v
                    break
                port.settle()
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
                    bus.port.sync_write(protocol, group[0].model.torque_enable_addr, 1, params)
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
        for protocol, plan in bus.plan.items():
            params = bus.params[protocol]
            for s, off, lo, hi, base, scale, top in plan:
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
                params[off] = t & 0xFF
                params[off + 1] = t >> 8    # the upper bytes of an XL goal (0..4095) stay 0
            ok = False
            try:
                ok = bus.port.sync_write(protocol, plan[0][0].model.goal_addr, plan[0][0].model.position_size, params)
            except OSError as e:          # serial.SerialException is an OSError
                raise HalFault(f"bus {bus.cfg.name} ({bus.cfg.device}): write failed ({e}): check the USB "
                               "adapter and its cable", bus.cfg.name) from None
            self.counters["transactions"] += 1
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

    def read(self) -> list[float | None]:
        """Present angles read this tick (None elsewhere); after activate, the whole pose."""
        if self._pose is not None:
            pose, self._pose = self._pose, None
            return list(pose)
        out = self._out
        for k in range(len(out)):
            out[k] = None
        now = self.clock.now_s()
        for bus in self.buses:
            if bus.port is not None:
                self._read_bus(bus, now, out)
        return list(out)

    def _read_bus(self, bus: _Bus, now: float, out: list) -> None:
        if self.sync_read_xl and bus.xl:
            health = now - bus.xl_health_t >= HEALTH_PERIOD_S
            if health:
                bus.xl_health_t = now
            self._xl_sync_read(bus, [s for s in bus.xl if not s.faulted], now, out, positions=True, health=health)
        # the one other transaction of this tick
        failing = [s for s in bus.servos if s.failing_since is not None and not s.faulted
                   and not (self.sync_read_xl and s.model.protocol == 2)]
        if failing:
            s = min(failing, key=lambda s: s.failing_since)
            self.counters["retries"] += 1
            if s.model.protocol == 1:
                self._ax_read(bus, s, now, out)
            else:
                self._xl_sync_read(bus, [s], now, out, positions=False, health=True)
            return
        if bus.xl and not self.sync_read_xl and now - bus.xl_health_t >= HEALTH_PERIOD_S:
            bus.xl_health_t = now
            self._xl_sync_read(bus, [s for s in bus.xl if not s.faulted], now, out, positions=False, health=True)
            return
        n = len(bus.ax)
        for _ in range(n):                  # round-robin: each AX every n ticks
            s = bus.ax[bus.next_ax]
            bus.next_ax = (bus.next_ax + 1) % n
            if not s.faulted:
                self._ax_read(bus, s, now, out)
                return

    def _ax_read(self, bus: _Bus, s: _Servo, now: float, out: list) -> None:
        health = now - s.health_t >= HEALTH_PERIOD_S
        size = AX_HEALTH_SIZE if health else 2
        value, error = bus.port.read_status(s.id, 1, AX_PRESENT_POSITION, size)
        self.counters["transactions"] += 1
        if value is None:
            self._failed(bus, s, now, error)
            return
        self._answered(s)
        out[s.index] = ticks_to_joint(s.joint, value & 0xFFFF)
        s.hw_bits = error & (AX_ERR_OVERLOAD | AX_ERR_OVERHEAT | AX_ERR_VOLTAGE)
        names = [n for bit, n in AX_ERROR_NAMES if error & bit]
        if health:
            s.health_t = now
            s.voltage_v = ((value >> 48) & 0xFF) / 10.0
            s.temperature_c = float((value >> 56) & 0xFF)
        self._judge(s, names)

    def _xl_sync_read(self, bus: _Bus, group: list[_Servo], now: float, out: list, positions: bool,
                      health: bool) -> None:
        if not group:
            return
        if positions and health:
            addr, size = XL_PRESENT_POSITION, XL_POS_HEALTH_SIZE
        elif positions:
            addr, size = XL_PRESENT_POSITION, 4
        else:
            addr, size = XL_PRESENT_VOLTAGE, XL_HEALTH_SIZE
        got = bus.port.sync_read(addr, size, [s.id for s in group])
        self.counters["transactions"] += 1
        for s in group:
            value, error = got.get(s.id, (None, None))
            if value is None:
                self._failed(bus, s, now, error)
                continue
            self._answered(s)
            if positions:
                out[s.index] = ticks_to_joint(s.joint, signed32(value & 0xFFFFFFFF))
            if health:
                hv = value >> (8 * (XL_PRESENT_VOLTAGE - addr))
                s.health_t = now
                s.voltage_v = (hv & 0xFFFF) / 10.0
                s.temperature_c = float((hv >> 16) & 0xFF)
            if error & XL_ALERT:
                if s.hw_bits <= 0 or health:   # read the cause once, then once per health period
                    bits = bus.port.read(s.id, 2, XL_HARDWARE_ERROR, 1)
                    self.counters["transactions"] += 1
                    s.hw_bits = bits if bits is not None else (s.hw_bits or -1)
            else:
                s.hw_bits = 0
            names = [n for bit, n in XL_ERROR_NAMES if s.hw_bits > 0 and s.hw_bits & bit]
            if s.hw_bits and not names:
                names = ["hardware alert"]
            self._judge(s, names)

    def _answered(self, s: _Servo) -> None:
        s.failing_since = None

    def _failed(self, bus: _Bus, s: _Servo, now: float, error) -> None:
        """A missing or unusable reply: ride through until the servo's error budget runs out."""
        s.dropped += 1
        self.counters["dropped_replies"] += 1
        if s.failing_since is None:
            s.failing_since = now
            why = "no reply" if error is None else f"bad status 0x{error:02X}"
            self.emit("dropped_reply", joint=s.name, id=s.id, bus=bus.cfg.name, message=f"{s.name}: {why}")
            return
        if now - s.failing_since >= bus.cfg.error_budget_s:
            s.faulted = True
            raise HalFault(f"{s.name} (ID {s.id} on {bus.cfg.device}) has not answered for "
                           f"{now - s.failing_since:.2f} s (budget {bus.cfg.error_budget_s:g} s): check its cable "
                           "and power", s.name)

    def _judge(self, s: _Servo, names: list[str]) -> None:
        """Hardware errors and low input voltage, per the board's policy (stop | log)."""
        if s.voltage_v is not None and s.voltage_v < self.min_voltage_v and "input voltage" not in names:
            names = names + [f"input voltage {s.voltage_v:.1f} V below {self.min_voltage_v:g} V"]
        errors = tuple(names)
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
            "servos": {s.name: {"voltage_v": s.voltage_v, "temperature_c": s.temperature_c,
                                "errors": list(s.errors), "error_bits": s.hw_bits, "dropped_replies": s.dropped}
                       for s in self.servos},
            "counters": dict(self.counters),
            "clamps_by_joint": {k: v for k, v in self.clamps_by_joint.items() if v},
        }
