"""The loop's own Dynamixel packets: a bus's goals of a tick as one frame, and the
Protocol 1.0 read, built without dynamixel-sdk's per-packet Python.

Profiled on `run --hardware` against `polypod emulate` (docs/performance.md), the SDK's
packet code was most of the loop's CPU: each sync write assembled from Python lists,
its 2.0 CRC and byte stuffing copied byte by byte, and each reply gathered one
`readPort` call (a pyserial `select()` and `read()`) at a time. Here:

- `GoalFrame`: a bus's sync writes (one per protocol) laid out once in one buffer; a
  tick fills in the goal bytes in place, seals the checksum and the CRC (and stuffs a
  2.0 packet that needs it) and sends the frame with one write. On the wire it is the
  same bytes as the packets sent one after the other (a servo parses a byte stream; a
  1.0 servo ignores a 2.0 packet's ID).
- `read_request1`, `take_status1`: a 1.0 READ request built once per servo and its
  status packet found in the bytes that come back, with the SDK's rules (leading noise
  skipped, another ID's late reply passed over, a bad checksum a corrupt reply).

The SDK still opens and times the port (its PortHandler) and carries every other
transaction.
"""
from __future__ import annotations

SYNC_WRITE = 0x83           # the instruction, in both protocols
P1_READ = 0x02
P1_MAX_PACKET = 250        # the SDK's TXPACKET_MAX_LEN: the longest packet the servos take
BROADCAST = 0xFE


def _crc_table() -> tuple[int, ...]:
    """Protocol 2.0's CRC-16 (polynomial 0x8005, not reflected, initial value 0)."""
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else c << 1
        table.append(c & 0xFFFF)
    return tuple(table)


CRC_TABLE = _crc_table()
# the table's high and low bytes: the CRC kept as two bytes is all small integers, which
# Python never allocates (a 16-bit one is a new object at every step of every tick)
_CRC_HI = tuple(c >> 8 for c in CRC_TABLE)
_CRC_LO = tuple(c & 0xFF for c in CRC_TABLE)


def crc16(data, start: int = 0, end: int | None = None) -> int:
    hi = lo = 0
    table_hi, table_lo = _CRC_HI, _CRC_LO
    for b in memoryview(data)[start:end]:     # crc = (crc << 8) ^ TABLE[(crc >> 8) ^ b], bytewise
        i = hi ^ b
        hi, lo = lo ^ table_hi[i], table_lo[i]
    return hi << 8 | lo


def checksum1(data, start: int, end: int) -> int:
    return ~sum(memoryview(data)[start:end]) & 0xFF


class GoalFrame:
    """One bus's sync writes of `size`-byte values at `addr`, one per protocol, in one buffer.

    `groups`: [(protocol, addr, size, ids)]. `slot[(protocol, k)]` is where the k-th ID's
    value starts in `buf`; `seal()` completes the checksums before a send."""

    def __init__(self, groups):
        buf = bytearray()
        self.slot: dict[tuple[int, int], int] = {}
        self.packets = []            # (protocol, start, end) in buf
        for protocol, addr, size, ids in groups:
            start = len(buf)
            body = len(ids) * (1 + size)
            if protocol == 1:
                length = body + 4
                if length + 4 > P1_MAX_PACKET:
                    raise ValueError(f"a 1.0 sync write to {len(ids)} servos is longer than {P1_MAX_PACKET} bytes")
                buf += bytes([0xFF, 0xFF, BROADCAST, length, SYNC_WRITE, addr, size])
            else:
                length = body + 7
                buf += bytes([0xFF, 0xFF, 0xFD, 0x00, BROADCAST, length & 0xFF, length >> 8, SYNC_WRITE,
                              addr & 0xFF, addr >> 8, size & 0xFF, size >> 8])
            for k, dxl_id in enumerate(ids):
                buf.append(dxl_id)
                self.slot[protocol, k] = len(buf)
                buf += bytes(size)
            buf += bytes(1 if protocol == 1 else 2)
            self.packets.append((protocol, start, len(buf)))
        self.buf = buf

    def seal(self) -> bytes | bytearray:
        """The bytes to send: checksums in place. A 2.0 packet with FF FF FD in its body
        goes byte-stuffed, in a copy (never for goals, whose upper bytes are 0; the SDK
        4.1.0 would send it unstuffed)."""
        buf, stuffed = self.buf, False
        for protocol, start, end in self.packets:
            if protocol == 1:
                buf[end - 1] = checksum1(buf, start + 2, end - 1)
            else:
                stuffed = stuffed or buf.find(b"\xff\xff\xfd", start + 7, end - 2) >= 0
                crc = crc16(buf, start, end - 2)
                buf[end - 2], buf[end - 1] = crc & 0xFF, crc >> 8
        if not stuffed:
            return buf
        out = bytearray()
        for protocol, start, end in self.packets:
            out += buf[start:end] if protocol == 1 else stuff2(buf[start:end])
        return out


def stuff2(packet) -> bytearray:
    """A sealed 2.0 packet byte-stuffed: FD after every FF FF FD from the instruction on,
    the length and the CRC made again."""
    body = bytes(packet[7:-2]).replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")
    length = len(body) + 2
    out = bytearray(packet[:5]) + bytes([length & 0xFF, length >> 8]) + body
    crc = crc16(out)
    return out + bytes([crc & 0xFF, crc >> 8])


def read_request1(dxl_id: int, addr: int, size: int) -> bytes:
    packet = bytearray([0xFF, 0xFF, dxl_id, 4, P1_READ, addr, size, 0])
    packet[7] = checksum1(packet, 2, 7)
    return bytes(packet)


def take_status1(buf: bytearray, dxl_id: int) -> tuple[str, bytes | None]:
    """Look for `dxl_id`'s 1.0 status packet at the front of `buf`, consuming what is
    passed over. ("ok", packet), ("corrupt", None), or ("more", None) when it needs
    more bytes. As the SDK's rxPacket: noise before a header is dropped, a header with
    an impossible ID, length or error byte is slid past; a whole packet with a bad
    checksum is corrupt; another servo's valid packet (a late reply) is passed over."""
    while True:
        i = buf.find(b"\xff\xff")
        if i < 0:
            del buf[:len(buf) - 1 if buf[-1:] == b"\xff" else len(buf)]
            return "more", None
        del buf[:i]
        if len(buf) < 5:
            return "more", None
        if buf[2] > 0xFD or buf[3] > P1_MAX_PACKET or buf[4] > 0x7F:
            del buf[0]
            continue
        n = buf[3] + 4
        if len(buf) < n:
            return "more", None
        packet = bytes(buf[:n])
        del buf[:n]
        if packet[-1] != checksum1(packet, 2, n - 1):
            return "corrupt", None
        if packet[2] == dxl_id:
            return "ok", packet
