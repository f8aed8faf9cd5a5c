"""Finding Dynamixel servos on a bus: every baud, both protocols, unicast or broadcast,
and telling one servo from two with one ID (`answer`: their replies overlap).

Used by `polypod calibrate` (scan, set-id, setup), `polypod servo`, `polypod doctor`
(where is a servo that does not answer at the board's baud?) and the backend's
configure. Works on a `DxlPort`.
"""
from __future__ import annotations

from dataclasses import dataclass

from polypod.boards.servos import MODELS, product
from polypod.hal.dynamixel_port import RETURN_DELAY_MAX_MS
from polypod.hal.interfaces import HalConfigError

FACTORY_RETURN_DELAY_MS = 0.5   # 250 x 2 us: new servos answer this late
MARGIN_MS = 1.0                 # scheduling slack on top of wire time and latency
# Talking to servos we know are there (not the loop, not a scan): a lost reply costs
# this wait, a servo that answers costs nothing extra, so be generous.
KNOWN_SERVO_WAIT_MS = 10.0
GARBLE_WAIT_MS = 50.0          # how long a ping waits before its bytes are called garbled


def duplicate_text(dxl_id: int) -> str:
    return (f"possible duplicate ID {dxl_id}: its replies overlap (bad checksums, wrong lengths or extra bytes), "
            "as when two servos have one ID")


@dataclass(frozen=True)
class Found:
    id: int
    model_number: int
    protocol: int
    baud: int
    duplicate: bool = False   # its replies overlap: two servos answering to one ID (model_number 0 if none was whole)
    echo: bool = False        # what came back was the packet sent: the port echoes, no servo answered

    @property
    def model(self) -> str:
        return "?" if self.duplicate and not self.model_number else product(self.model_number)

    def where(self) -> str:
        state = " (overlapping replies)" if self.duplicate else ""
        return f"{self.model} at {self.baud} bps, protocol {self.protocol}.0{state}"


def stray_wait_ms(port, protocol: int) -> float:
    """How long after a whole ping reply a second servo's reply to the same ping can
    still arrive: the longest return delay, two replies' wire time (1.0 pings by a read
    too), the USB latency timer, slack."""
    reply_bytes = 14 if protocol == 2 else 8
    return RETURN_DELAY_MAX_MS + 2 * reply_bytes * 10 / port.baud * 1e3 + port.usb_latency_ms + MARGIN_MS


def _overlap(port, protocol: int, wait_ms: float) -> bool:
    """Did the ping just made meet another servo's reply? Its bytes made no valid reply
    (dynamixel-sdk's COMM_RX_CORRUPT: bad checksum, wrong length), or bytes came within
    `wait_ms` after a whole one. (Bytes left before it, the callers count: the port's
    `discarded`.)"""
    from dynamixel_sdk.robotis_def import COMM_RX_CORRUPT
    if port.last_result == COMM_RX_CORRUPT:
        return True
    if port.last_result != 0:
        return False
    return port.stray_bytes(wait_ms) > 0


def answer(port, dxl_id: int, protocol: int, attempts: int = 1) -> tuple[int | None, bool]:
    """(model number or None, possible duplicate) of one ID: pinged up to `attempts`
    times until it answers, then once more, each whole reply listened after for a
    second one. What looks like overlap is asked again, patiently, until two tries agree
    (a reply that was merely late, on a busy machine, completes; a duplicate overlaps)."""
    model, seen = None, False
    wait_ms = stray_wait_ms(port, protocol)
    for k in range(attempts):
        if k:
            port.settle()
        model = port.ping(dxl_id, protocol)
        seen = _overlap(port, protocol, wait_ms)
        if model is not None or seen:
            break
    if model is None and not seen:
        return None, False
    if not seen:    # once more: a second servo's reply later than the wait is dropped as this ping goes out
        before = port.port.discarded
        again = port.ping(dxl_id, protocol)
        model = model if again is None else again
        seen = _overlap(port, protocol, wait_ms) or port.port.discarded > before
        if not seen:
            return model, False
    return _patient(port, dxl_id, protocol, model)


def recheck(port, dxl_id: int, protocol: int) -> tuple[int | None, bool]:
    """A servo that should be there but did not answer, asked again with a long timeout:
    (model number or None, pings only). Pings only: a 1.0 servo left at status return
    level 0, which answers a bare ping but no read (the SDK's 1.0 ping reads too)."""
    before = port.port.fixed_timeout_ms
    port.set_timeout_ms(GARBLE_WAIT_MS + port.latency_ms)
    try:
        model = port.ping(dxl_id, protocol, retries=1)
        if model is None and protocol == 1 and port.answers_ping(dxl_id, 1):
            model = port.read(dxl_id, 1, 0, 2, retries=1)       # the model number, by itself
            return model, model is None
        return model, False
    finally:
        port.set_timeout_ms(before)


def pings_only_text(dxl_id: int, device: str) -> str:
    return (f"ID {dxl_id} answers Protocol 1.0 pings but no reads (status return level 0): polypod servo "
            f"write status_return_level 2 --id {dxl_id} --yes --port {device} brings it back")


def taken(port, dxl_id: int, protocol: int) -> bool:
    """Is this ID someone's? A whole reply, or replies that overlap (never "free")."""
    model, duplicate = answer(port, dxl_id, protocol, attempts=3)
    return model is not None or duplicate


def _patient(port, dxl_id: int, protocol: int, model: int | None, tries: int = 6) -> tuple[int | None, bool]:
    """Ask again with a long timeout until two tries agree: two that overlap (bytes that
    made no reply, or bytes before or after a whole one), or two whole replies alone.
    A try that gets nothing says nothing. Undecided: a duplicate if any try overlapped."""
    overlapped = alone = 0
    before = port.port.fixed_timeout_ms
    port.set_timeout_ms(GARBLE_WAIT_MS + port.latency_ms)
    try:
        for _ in range(tries):
            discarded = port.port.discarded
            port.settle()                       # (a late second reply to the last ping is dropped here)
            got = port.ping(dxl_id, protocol)
            if _overlap(port, protocol, GARBLE_WAIT_MS / 5 + port.usb_latency_ms) or port.port.discarded > discarded:
                overlapped += 1
            elif got is not None:
                alone += 1
            model = got if got is not None else model
            if overlapped == 2 or alone == 2:
                break
    finally:
        port.set_timeout_ms(before)
    return model, overlapped > alone or (overlapped > 0 and alone < 2)


def combos(bauds: list[int] | None = None, protocols=(1, 2)) -> list[tuple[int, int]]:
    """(baud, protocol) pairs where a supported servo can be: Protocol 1.0 at every
    model's rates (a 2.0 servo can be switched to 1.0), 2.0 at the 2.0 models'.
    Factory rates first, so a new servo shows up early."""
    rates = {1: {b for m in MODELS.values() for b in m.baud_codes},
             2: {b for m in MODELS.values() if m.protocol == 2 for b in m.baud_codes}}
    first = {1_000_000: 0, 57_600: 1}
    out = [(b, p) for p in protocols for b in rates[p] if bauds is None or b in bauds]
    return sorted(out, key=lambda bp: (first.get(bp[0], 2), -bp[0], bp[1]))


def ping_timeout_ms(baud: int, protocol: int, latency_ms: float) -> float:
    """Wire time of a ping and its reply, the factory return delay, USB latency, slack."""
    n_bytes = 12 if protocol == 1 else 24
    return n_bytes * 10 / baud * 1e3 + FACTORY_RETURN_DELAY_MS + latency_ms + MARGIN_MS


def broadcast_ms(baud: int) -> float:
    """What dynamixel-sdk waits after a 2.0 broadcast ping (14-byte replies, 3 ms an ID)."""
    return 14 * 252 * 10 / baud * 1e3 + 3 * 252 + 16


def find(port, pairs, ids, latency_ms: float, timeout_ms: float | None = None, attempts: int = 1,
         progress=None, extra_ms: float = 0.0) -> tuple[list[Found], list[int]]:
    """Every servo among `ids` that answers at the (baud, protocol) pairs (each up to
    `attempts` times), a possible duplicate ID marked; also the bauds the SDK could
    not set. Per pair: unicast pings with a short timeout (or `timeout_ms`; `extra_ms`
    more for servos that should be there), or a 2.0 broadcast ping where that costs
    less (many IDs, slow baud), whose finds are then checked one by one for overlap."""
    found, skipped, current = [], [], None
    for baud, protocol in pairs:
        if baud != current:
            try:
                port.set_baud(baud)
            except HalConfigError:
                skipped.append(baud)
                continue
            current = baud
        t_ms = (timeout_ms or ping_timeout_ms(baud, protocol, latency_ms)) + extra_ms
        port.set_timeout_ms(t_ms)
        if progress:
            progress(f"{baud} bps, protocol {protocol}.0 ...")
        todo, heard = ids, {}
        if protocol == 2 and len(ids) * t_ms * attempts > broadcast_ms(baud):
            from dynamixel_sdk.robotis_def import COMM_RX_CORRUPT
            heard = {i: m for i, m in port.broadcast_ping().items() if i in ids}
            # bytes that made no reply: two servos answered in one ID's turn; find which, one by one
            todo = [i for i in ids if i not in heard] if port.last_result == COMM_RX_CORRUPT else []
            todo = sorted([*heard, *todo])
        here = []
        for i in todo:
            model, duplicate = answer(port, i, protocol, attempts + (i in heard))
            model = model if model is not None else heard.get(i)
            if model is not None or duplicate:
                here.append(Found(i, model or 0, protocol, baud, duplicate, echo=port.port.echoed))
        if progress:
            progress(f"{baud} bps, protocol {protocol}.0: " + (", ".join(f"ID {f.id}" for f in here) or "none"),
                     done=True)
        found += here
    return found, skipped


def not_a_bus(found: list[Found], probed: int) -> str:
    """Why what a scan found is not servos, or "": the port echoes what it sends (every
    'reply' the packet itself: a 1.0 ping then reads as model 512), or most of the IDs
    probed at one baud answered with bytes that make no reply (another device, or line
    noise)."""
    if any(f.echo for f in found):
        return ("the port echoes what it sends (a loopback, TX wired to RX, or an adapter in echo mode): what "
                "came back was polypod's own packets, not a servo's reply")
    by_rate: dict[tuple[int, int], list[Found]] = {}
    for f in found:
        by_rate.setdefault((f.baud, f.protocol), []).append(f)
    for (baud, protocol), fs in sorted(by_rate.items()):
        garbled = [f for f in fs if f.duplicate and not f.model_number]
        if len(garbled) >= 8 and len(garbled) >= probed // 2:
            return (f"{len(garbled)} of {probed} IDs answered at {baud} bps, protocol {protocol}.0 with bytes that "
                    "make no reply: another device, or noise on the line, not servos")
    return ""


def duplicates(found: list[Found]) -> dict[int, list[Found]]:
    by_id: dict[int, list[Found]] = {}
    for f in found:
        by_id.setdefault(f.id, []).append(f)
    return {i: fs for i, fs in by_id.items() if len(fs) > 1}


def patient(port, baud: int | None = None) -> None:
    """Set `baud` (if given) and a timeout for known servos: 40 bytes of wire time
    (request and reply of the longest read here) plus KNOWN_SERVO_WAIT_MS."""
    if baud is not None:
        port.set_baud(baud)
    port.set_timeout_ms(40 * 10 / port.baud * 1e3 + KNOWN_SERVO_WAIT_MS + port.latency_ms)


def ping_known(port, dxl_id: int, protocol: int, attempts: int = 3) -> int | None:
    """Model number of a servo that should be there, asked up to `attempts` times."""
    return port.ping(dxl_id, protocol, retries=attempts - 1)
