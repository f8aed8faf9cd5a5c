"""One Dynamixel bus: the serial port, and its transactions over dynamixel-sdk.

A bus is a serial device path (USB adapter, UART, pseudo-terminal) and a baud. One
port carries both protocols, one transaction at a time. Packets are built by the
SDK; where its defaults are wrong for a fixed-rate loop it is steered (timeouts),
and its known pitfalls are stepped around (docs/hardware.md, "dynamixel-sdk 4.1.0 pitfalls").
dynamixel_sdk and serial are imported inside functions so the simulator runs on
any machine.
"""
from __future__ import annotations

import errno
import os
import select
import time
from pathlib import Path

from polypod.hal.dynamixel_table import AX_BAD_READ, AX_BAD_WRITE, XL_ERRNUM_MASK
from polypod.hal.dynamixel_wire import GoalFrame, read_request1, take_status1
from polypod.hal.interfaces import HalConfigError

# dynamixel_sdk.robotis_def's result codes, without importing the SDK at import time
COMM_SUCCESS, COMM_TX_FAIL, COMM_RX_TIMEOUT, COMM_RX_CORRUPT = 0, -1001, -3001, -3002
RETURN_DELAY_MAX_MS = 0.508  # register maximum 254 x 2 us: what an unconfigured servo may wait
# The rates dynamixel-sdk 4.1 opens a port at (the termios speeds its PortHandler maps; it
# cannot set another, such as the AX-12A's 200k, 250k and 400k): a servo at any other rate
# is out of polypod's reach (docs/hardware.md, "Baud rates")
SDK_BAUDS = frozenset({9_600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 576_000, 921_600,
                       1_000_000, 1_152_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000})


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
            replies_until_ms: float | None = None   # a tick's reads: replies awaited until then
            own_timeout_ms = 0.0
            late_replies = 0       # came after their own timeout, and were taken all the same
            _late_counted = False

            def setPacketTimeout(self, packet_length):
                # packet_length = the reply's bytes; the request is of the same order, so
                # twice the reply's wire time, plus the allowance for USB latency and scheduling
                self.packet_start_time = self.getCurrentTime()
                self._late_counted = False
                if self.fixed_timeout_ms is not None:
                    self.packet_timeout = self.own_timeout_ms = self.fixed_timeout_ms
                    return
                self.own_timeout_ms = (2.0 * self.tx_time_per_byte * packet_length + self.return_delay_ms
                                       + self.latency_ms)
                self.packet_timeout = self.own_timeout_ms
                if self.replies_until_ms is not None:
                    self.packet_timeout = max(self.own_timeout_ms, self.replies_until_ms - self.packet_start_time)

            def readPort(self, length):
                # The SDK polls this in a tight loop until its deadline. Waiting in
                # select() for the first byte instead frees the core (and the GIL)
                # while the reply is on its way; the deadline is unchanged. The bytes
                # are read from the descriptor pyserial opened (non-blocking), without
                # its select() before every read.
                if length <= 0:             # more came than the SDK waited for: nothing to read
                    return b""
                data = _read_now(self.ser, length)
                if data:
                    self.took(data, waited=False)
                elif self.packet_timeout > 0:
                    left_ms = self.packet_timeout - self.getTimeSinceStart()
                    if left_ms > 0 and select.select([self.ser.fd], [], [], min(left_ms, 100.0) / 1e3)[0]:
                        data = _read_ready(self.ser, length)
                        self.took(data)
                return data

            def getCurrentTime(self):
                # the SDK's is the wall clock (time.time), which NTP may step: a timeout is monotonic
                return time.monotonic() * 1e3

            def took(self, data: bytes, waited: bool = True) -> None:
                """Bytes of a reply came: kept for the echo check, counted late if they came
                after a wait past its own timeout. Bytes found waiting (`waited` False) may have
                come at any time since the request (one sent ahead: DxlPort.ask)."""
                if len(self.read_back) < 2 * len(self.last_packet):
                    self.read_back += data
                if waited and not self._late_counted and self.getTimeSinceStart() > self.own_timeout_ms:
                    self._late_counted = True
                    self.late_replies += 1

            tx_only = False
            discarded = 0          # bytes found waiting when a packet went out: replies nobody asked for

            def clearPort(self):
                # the SDK flushes the input before every packet; a broadcast that waits
                # for no reply has nothing to protect (the next read flushes anyway).
                # Read out, not flushed: one system call when nothing waits, as nearly always
                if not self.tx_only:
                    while got := _read_now(self.ser, 4096):
                        self.discarded += len(got)

            last_packet = b""      # what went out last, and what came back since: a port that
            read_back = b""        # echoes (a loopback, an adapter in echo mode) hands the packet back

            @property
            def echoed(self) -> bool:
                return bool(self.last_packet) and self.read_back.startswith(self.last_packet)

            def writePort(self, packet):
                self.last_packet, self.read_back = bytes(packet), b""
                try:
                    n = os.write(self.ser.fd, self.last_packet)   # the whole packet, nearly always
                except BlockingIOError:
                    n = 0
                if n < len(packet):                # the output buffer is full: pyserial waits it out
                    n += self.ser.write(self.last_packet[n:]) or 0
                self.bytes_written += n or 0
                self.packets_written += 1
                return n

        _PORT_CLASS = TimedPortHandler
    return _PORT_CLASS


def _read_now(ser, length: int) -> bytes:
    """What is waiting on pyserial's non-blocking descriptor, up to `length` (> 0) bytes."""
    if ser.fd is None:
        raise OSError(errno.EBADF, "the port is closed")
    try:
        return os.read(ser.fd, length)
    except (BlockingIOError, InterruptedError):
        return b""


def _read_ready(ser, length: int) -> bytes:
    """After select() said readable: the bytes, or the error pyserial raises for nothing
    there (an adapter unplugged)."""
    data = _read_now(ser, length)
    if not data:
        raise OSError(errno.EIO, "device reports readiness to read but returned no data (device disconnected "
                                 "or multiple access on port?)")
    return data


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
        self._requests: dict[tuple[int, int, int], bytes] = {}     # the 1.0 read requests, built once
        self._asked: tuple | None = None             # a read sent ahead (ask, ask_sync)
        # the USB latency timer, where the system has one: how long the adapter may hold a reply
        self.usb_latency_ms = float(latency_timer_ms(device) or 0)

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

    def await_replies_for(self, ms: float | None) -> None:
        """From now, each reply may be awaited until `ms` from now if its own timeout
        ends sooner (a tick's read allowance, hal.budget); None: its own timeout only."""
        self.port.replies_until_ms = None if ms is None else self.port.getCurrentTime() + ms

    @property
    def late_replies(self) -> int:
        return self.port.late_replies

    def settle(self) -> None:
        """After a failed transaction: let a late reply arrive, then drop it, so an
        immediate retry cannot take it for its own answer."""
        time.sleep(max(0.002, 2e-3 * self.latency_ms))
        self.port.clearPort()

    def close(self) -> None:
        try:
            if self.port.is_open:
                self.port.closePort()
        except OSError:
            pass

    def stray_bytes(self, wait_ms: float) -> int:
        """Bytes that arrive within `wait_ms` after a transaction ended, read and dropped:
        after a whole reply, nothing should (a second servo answering to the same ID)."""
        ser = self.port.ser
        n, deadline = 0, time.monotonic() + wait_ms / 1e3
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([ser.fileno()], [], [], left)[0]:
                break
            got = ser.read(ser.in_waiting or 1)
            if not got:
                break
            n += len(got)
        return n

    def _again(self, retries: int, attempt):
        """attempt(), and up to `retries` more times while no valid reply comes back (the
        line settles in between). A servo that answers with an error is not asked again."""
        result = attempt()
        for _ in range(retries):
            if self.last_result == 0:
                break
            self.settle()
            result = attempt()
        return result

    # ---- transactions
    def ping(self, dxl_id: int, protocol: int, retries: int = 0) -> int | None:
        """Model number, or None if nothing answered."""
        return self._again(retries, lambda: self._ping(dxl_id, protocol))

    def _ping(self, dxl_id: int, protocol: int) -> int | None:
        try:
            model, result, error = self.ph[protocol].ping(self.port, dxl_id)
        except IndexError:
            # a reply without the data asked for (1.0 pings by reading the model number):
            # a late reply to an earlier instruction of this ID, or a second servo's reply,
            # taken as the answer. No valid reply, then: a corrupt one.
            self.port.is_using = False
            self.last_result, self.last_error = COMM_RX_CORRUPT, 0
            return None
        self.last_result, self.last_error = result, error
        return model if result == 0 else None

    def answers_ping(self, dxl_id: int, protocol: int) -> bool:
        """Does a status packet come back to a bare ping? The SDK's 1.0 ping also reads the
        model number, which a servo at status return level 0 does not answer."""
        if protocol == 2:
            return self.ping(dxl_id, 2) is not None
        from dynamixel_sdk.protocol1_packet_handler import PKT_ID, PKT_INSTRUCTION, PKT_LENGTH
        from dynamixel_sdk.robotis_def import INST_PING
        packet = [0] * 6
        packet[PKT_ID], packet[PKT_LENGTH], packet[PKT_INSTRUCTION] = dxl_id, 2, INST_PING
        _, result, error = self.ph[1].txRxPacket(self.port, packet)
        self.last_result, self.last_error = result, error
        return result == 0

    def broadcast_ping(self) -> dict[int, int]:
        """Protocol 2.0: {id: model number} of every 2.0 servo at this baud."""
        found, result = self.ph[2].broadcastPing(self.port)
        self.last_result = result
        return {i: v[0] for i, v in (found or {}).items()}

    def read_status(self, dxl_id: int, protocol: int, addr: int, size: int,
                    retries: int = 0) -> tuple[int | None, int | None]:
        """(value, status error byte); (None, None) when no valid reply came back, after
        `retries` more tries.

        An error reply carries no data: 2.0 readTxRx then hands back the CRC as data
        (docs/hardware.md, "dynamixel-sdk 4.1.0 pitfalls"), so the value is trusted only
        when the error allows it."""
        return self._again(retries, lambda: self._read(dxl_id, protocol, addr, size))

    def _read(self, dxl_id: int, protocol: int, addr: int, size: int) -> tuple[int | None, int | None]:
        if protocol == 1:
            data, result, error = self._read1(dxl_id, addr, size)
        else:
            self._forget_asked()
            data, result, error = self.ph[2].readTxRx(self.port, dxl_id, addr, size)
        self.last_result, self.last_error = result, error
        if result != 0:
            return None, None
        bad = AX_BAD_READ if protocol == 1 else XL_ERRNUM_MASK
        if error & bad or len(data) != size:
            return None, error
        return int.from_bytes(bytes(data), "little"), error

    def ask(self, dxl_id: int, addr: int, size: int) -> None:
        """Send a 1.0 READ now, so its reply travels while the caller does other work; the
        next `read_status` of the same item takes the reply. That read must come next: any
        other read first lets the reply come and drops it."""
        self._forget_asked()
        self._asked = (1, dxl_id, addr, size) if self._send1(dxl_id, addr, size) else None

    def ask_sync(self, addr: int, size: int, ids: list[int]) -> None:
        """Protocol 2.0: send a sync read now; the next `sync_read` of the same takes the
        replies (as `ask`)."""
        self._forget_asked()
        if self.ph[2].syncReadTx(self.port, addr, size, list(ids), len(ids), False) == 0:
            self._asked = (2, addr, size, tuple(ids))
        else:
            self.port.is_using = False

    def _forget_asked(self) -> None:
        """Another read than the one sent ahead: its reply, on its way, must not be taken for this one's."""
        if self._asked is not None:
            self._asked = None
            self.settle()
            self.port.is_using = False      # after a sync read's request the SDK holds the port

    def _send1(self, dxl_id: int, addr: int, size: int) -> bool:
        port = self.port
        request = self._requests.get((dxl_id, addr, size))
        if request is None:
            request = self._requests[dxl_id, addr, size] = read_request1(dxl_id, addr, size)
        port.clearPort()
        if port.writePort(request) != len(request):
            return False
        port.setPacketTimeout(6 + size)
        return True

    def _read1(self, dxl_id: int, addr: int, size: int) -> tuple[bytes, int, int]:
        """A 1.0 READ (dynamixel_wire): (data, SDK result code, status error byte), with the
        SDK's timeout (the reply's length) on the SDK's port. What is already waiting is
        taken whatever the time (a read sent ahead by `ask`: it came while the caller worked)."""
        port = self.port
        if self._asked == (1, dxl_id, addr, size):
            self._asked = None
        else:
            self._forget_asked()
            if not self._send1(dxl_id, addr, size):
                return b"", COMM_TX_FAIL, 0
        deadline_ms = port.packet_start_time + port.packet_timeout
        fd, got, want = port.ser.fd, bytearray(), 6 + size
        while True:
            if data := _read_now(port.ser, max(1, want - len(got))):
                port.took(data, waited=False)
            else:
                left_ms = deadline_ms - port.getCurrentTime()
                if left_ms <= 0 or not select.select([fd], [], [], min(left_ms, 100.0) / 1e3)[0]:
                    return b"", COMM_RX_CORRUPT if got else COMM_RX_TIMEOUT, 0
                data = _read_ready(port.ser, max(1, want - len(got)))
                port.took(data)
            got += data
            found, packet = take_status1(got, dxl_id)
            if found == "ok":
                return packet[5:-1], COMM_SUCCESS, packet[4]
            if found == "corrupt":
                return b"", COMM_RX_CORRUPT, 0

    def write_frame(self, frame: GoalFrame) -> bool:
        """A tick's sync writes in one write, no reply (dynamixel_wire.GoalFrame)."""
        port, data = self.port, frame.seal()
        ok = port.writePort(data) == len(data)
        port.packets_written += len(frame.packets) - 1      # writePort counted one
        self.last_result = 0 if ok else COMM_TX_FAIL
        return ok

    def read(self, dxl_id: int, protocol: int, addr: int, size: int, retries: int = 0) -> int | None:
        return self.read_status(dxl_id, protocol, addr, size, retries)[0]

    def write_status(self, dxl_id: int, protocol: int, addr: int, size: int, value: int,
                     retries: int = 0) -> int | None:
        """Write with reply: the status error byte, or None if no reply came back (after
        `retries` more tries: writing the same value again does no harm)."""
        data = _le(value, size)
        if protocol == 2 and _needs_stuffing([0x03, addr & 0xFF, addr >> 8, *data]):
            raise ValueError(f"{self.device}: writing {value} to address {addr} of ID {dxl_id} needs byte "
                             "stuffing, which dynamixel-sdk 4.1.0 drops; choose another value")

        def attempt():
            result, error = self.ph[protocol].writeTxRx(self.port, dxl_id, addr, size, data)
            self.last_result, self.last_error = result, error
            return error if result == 0 else None
        return self._again(retries, attempt)

    def write(self, dxl_id: int, protocol: int, addr: int, size: int, value: int, retries: int = 0) -> bool:
        error = self.write_status(dxl_id, protocol, addr, size, value, retries)
        bad = AX_BAD_WRITE if protocol == 1 else XL_ERRNUM_MASK
        return error is not None and not error & bad

    def reboot(self, dxl_id: int) -> bool:
        """Protocol 2.0 reboot (clears a hardware error); True when the servo acknowledged it."""
        result, error = self.ph[2].reboot(self.port, dxl_id)
        self.last_result, self.last_error = result, error
        return result == 0 and not error & XL_ERRNUM_MASK

    def factory_reset(self, dxl_id: int, protocol: int, option: int = 0xFF) -> bool:
        """The servo's factory reset. Protocol 2.0 `option`: 0xFF everything, 0x01 all but
        the ID, 0x02 all but the ID and baud; Protocol 1.0 always resets everything."""
        ph = self.ph[protocol]
        result, error = ph.factoryReset(self.port, dxl_id) if protocol == 1 else ph.factoryReset(self.port, dxl_id, option)
        self.last_result, self.last_error = result, error
        bad = AX_BAD_WRITE if protocol == 1 else XL_ERRNUM_MASK
        return result == 0 and not error & bad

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

    def sync_read(self, addr: int, size: int, ids: list[int], retries: int = 0) -> dict[int, tuple[int | None, int]]:
        """Protocol 2.0: {id: (value or None, error)} for the IDs that answered; those
        that did not are asked again by up to `retries` more sync reads.

        The replies are taken one status packet at a time and matched by ID, so a
        silent servo costs only itself (the SDK's GroupSyncRead stops at the first
        missing reply and drops the error bytes)."""
        out = self._sync_read(addr, size, ids)
        for _ in range(retries):
            todo = [i for i in ids if i not in out]
            if not todo:
                break
            self.settle()
            out.update(self._sync_read(addr, size, todo))
        return out

    def _sync_read(self, addr: int, size: int, ids: list[int]) -> dict[int, tuple[int | None, int]]:
        from dynamixel_sdk.protocol2_packet_handler import PKT_ERROR, PKT_ID, PKT_LENGTH_H, PKT_LENGTH_L, PKT_PARAMETER0
        ph, port = self.ph[2], self.port
        out: dict[int, tuple[int | None, int]] = {}
        if self._asked == (2, addr, size, tuple(ids)):
            self._asked, result = None, 0
        else:
            self._forget_asked()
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
