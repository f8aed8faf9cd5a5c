"""Finding Dynamixel servos on a bus: every baud, both protocols, unicast or broadcast.

Used by `polypod calibrate` (scan, set-id, setup) and `polypod doctor` (where is a
servo that does not answer at the board's baud?). Works on a `DxlPort`.
"""
from __future__ import annotations

from dataclasses import dataclass

from polypod.boards.servos import AX_BAUD_CODES, XL_BAUD_CODES, product
from polypod.hal.interfaces import HalConfigError

FACTORY_RETURN_DELAY_MS = 0.5   # 250 x 2 us: new servos answer this late
MARGIN_MS = 1.0                 # scheduling slack on top of wire time and latency
# Talking to servos we know are there (not the loop, not a scan): a lost reply costs
# this wait, a servo that answers costs nothing extra, so be generous.
KNOWN_SERVO_WAIT_MS = 10.0
GARBLE_WAIT_MS = 50.0          # how long a ping waits before its bytes are called garbled


def garbled_text(dxl_id: int) -> str:
    return f"replies from ID {dxl_id} are garbled: two servos may share it"


@dataclass(frozen=True)
class Found:
    id: int
    model_number: int
    protocol: int
    baud: int
    garbled: bool = False     # bytes came back, never a whole reply: two servos answering at once

    @property
    def model(self) -> str:
        return "?" if self.garbled else product(self.model_number)

    def where(self) -> str:
        state = " (garbled replies)" if self.garbled else ""
        return f"{self.model} at {self.baud} bps, protocol {self.protocol}.0{state}"


def is_garbled(port, dxl_id: int, protocol: int, tries: int = 3) -> bool:
    """After pings of `dxl_id` went unanswered: do bytes come back that never make a
    valid reply (dynamixel-sdk's COMM_RX_CORRUPT), at least twice in `tries` pings? On
    a real bus that is two servos with one ID whose replies collide."""
    from dynamixel_sdk.robotis_def import COMM_RX_CORRUPT
    corrupt = 0
    before = port.port.fixed_timeout_ms
    # patient: a reply that was merely late (a busy machine) completes, a collision never does
    port.set_timeout_ms(GARBLE_WAIT_MS + port.latency_ms)
    try:
        for _ in range(tries):
            if port.ping(dxl_id, protocol) is not None:
                return False
            corrupt += port.last_result == COMM_RX_CORRUPT
    finally:
        port.set_timeout_ms(before)
    return corrupt >= 2


def combos(bauds: list[int] | None = None, protocols=(1, 2)) -> list[tuple[int, int]]:
    """(baud, protocol) pairs where a supported servo can be: Protocol 1.0 at the
    AX-12A's rates and the XL430's (an XL430 can be switched to 1.0), 2.0 at the
    XL430's. Factory rates first, so a new servo shows up early."""
    rates = {1: set(AX_BAUD_CODES) | set(XL_BAUD_CODES), 2: set(XL_BAUD_CODES)}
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
    """Every servo among `ids` that answers at the (baud, protocol) pairs; also the
    bauds the SDK could not set. Per pair: unicast pings with a short timeout (or
    `timeout_ms`; `extra_ms` more for servos that should be there), or a 2.0
    broadcast ping where that costs less (many IDs, slow baud)."""
    found, skipped, current = [], [], None
    for baud, protocol in pairs:
        if baud != current:
            try:
                port.set_baud(baud)
            except HalConfigError:
                skipped.append(baud)
                continue
            current = baud
        t_ms = timeout_ms or ping_timeout_ms(baud, protocol, latency_ms) + extra_ms
        port.set_timeout_ms(t_ms)
        if progress:
            progress(f"{baud} bps, protocol {protocol}.0 ...")
        here = []
        unicast = not (protocol == 2 and len(ids) * t_ms * attempts > broadcast_ms(baud))
        if not unicast:
            from dynamixel_sdk.robotis_def import COMM_RX_CORRUPT
            for i, model in sorted(port.broadcast_ping().items()):
                if i in ids:
                    here.append(Found(i, model, 2, baud))
            # bytes that made no reply: two servos answered in one ID's turn; find which, one by one
            unicast = port.last_result == COMM_RX_CORRUPT
            ids = [i for i in ids if not any(f.id == i for f in here)] if unicast else ids
        if unicast:
            from dynamixel_sdk.robotis_def import COMM_RX_CORRUPT
            for i in ids:
                corrupt = False
                for _ in range(attempts):
                    model = port.ping(i, protocol)
                    if model is not None:
                        here.append(Found(i, model, protocol, baud))
                        break
                    corrupt = corrupt or port.last_result == COMM_RX_CORRUPT
                else:
                    if corrupt and is_garbled(port, i, protocol):
                        here.append(Found(i, 0, protocol, baud, garbled=True))
        if progress:
            progress(f"{baud} bps, protocol {protocol}.0: " + (", ".join(f"ID {f.id}" for f in here) or "none"),
                     done=True)
        found += here
    return found, skipped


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
    for _ in range(attempts):
        model = port.ping(dxl_id, protocol)
        if model is not None:
            return model
    return None
