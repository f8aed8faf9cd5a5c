"""Bus budget: the bytes and wire time of each transaction of a tick, from a board.

It follows what the backends do (hal.dynamixel, hal.mpr121), per Dynamixel bus:
one sync write per protocol every tick; one other transaction (the next AX-12A
round-robin read, which carries the AX health about once a second, or once a second
the XL430 health sync read in its place); optionally a sync read of XL430 positions.
The toe sensors' transactions are their driver's (`i2c_transactions`: per MPR121
chip, one block read of the electrodes in use). The buses are served one
after the other in the loop's thread, so their times add. The highest loop rate lets
the worst tick's bus time take at most BUS_SHARE of the period (the rest is compute
and scheduling jitter).

Packet sizes (e-manual): 1.0 = FF FF ID LEN INST params CHK (6 + params);
2.0 = FF FF FD 00 ID LEN LEN INST params CRC CRC (10 + params). 10 bits a byte on
the wire (start, 8 data, stop). I2C: 9 bits a byte (ACK) plus start, repeated start, stop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from polypod.boards.servos import MODELS
from polypod.hal.dynamixel import HEALTH_PERIOD_S, xl_read_period_s
from polypod.hal.dynamixel_table import health_span, voltage_span
from polypod.hal.drivers import sensor_module
from polypod.hal.interfaces import HalConfigError

BUS_SHARE = 0.75
BITS_PER_UART_BYTE = 10


class BusBudgetError(HalConfigError, ValueError):
    """The loop rate asks more than the buses carry (a ValueError too, for the CLI)."""


@dataclass(frozen=True)
class Transaction:
    bus: str
    what: str
    bytes_out: int
    bytes_in: int
    time_ms: float          # wire time plus, for a reply, the bus's latency allowance
    every_ticks: float      # 1 = every tick; K = once in K ticks (on average)
    slot: str = ""          # transactions sharing a slot replace each other (worst one counts)


def sync_write1(n: int, size: int) -> int:
    return 8 + n * (1 + size)


def sync_write2(n: int, size: int) -> int:
    return 14 + n * (1 + size)


def read1(size: int) -> tuple[int, int]:
    return 8, 6 + size


def sync_read2(n: int, size: int) -> tuple[int, int]:
    return 14 + n, n * (11 + size)


def i2c_block_read_bits(n: int) -> int:
    # S, address+W, register, Sr, address+R, n data bytes, P (each byte 8 bits + ACK)
    return 1 + 9 + 9 + 1 + 9 + 9 * n + 1


def i2c_block_write_bits(n: int) -> int:
    # S, address+W, register, n data bytes, P
    return 1 + 9 + 9 + 9 * n + 1


@dataclass(frozen=True)
class I2CTiming:
    """Wire time of I2C transfers at the board's clock, for the sensor drivers' budgets."""
    clock_hz: float

    def read_ms(self, n: int) -> float:
        return i2c_block_read_bits(n) / self.clock_hz * 1e3

    def write_ms(self, n: int) -> float:
        return i2c_block_write_bits(n) / self.clock_hz * 1e3


def _names(joints) -> str:
    """The servo models of a protocol group, as ROBOTIS spells them: "AX-12A", "XL430-W250/2XL430-W250"."""
    return "/".join(dict.fromkeys(MODELS[j.model].product for j in joints))


def _uart_ms(n_bytes: int, baud: int) -> float:
    return n_bytes * BITS_PER_UART_BYTE / baud * 1e3


def transactions(board, sync_read_xl: bool | None = None) -> list[Transaction]:
    if sync_read_xl is None:
        sync_read_xl = board.sync_read_present
    rate = board.loop.rate_hz
    health_every = max(1.0, HEALTH_PERIOD_S * rate)
    out: list[Transaction] = []
    for bus in board.buses:
        joints = [j for j in board.joints if j.bus == bus.name]
        ax = [j for j in joints if MODELS[j.model].protocol == 1]
        xl = [j for j in joints if MODELS[j.model].protocol == 2]
        ax_name, xl_name = _names(ax), _names(xl)
        ax_model = MODELS[ax[0].model] if ax else None
        xl_model = MODELS[xl[0].model] if xl else None
        lat = bus.latency_ms

        def add(what, b_out, b_in, every, slot=""):
            t = _uart_ms(b_out + b_in, bus.baud) + (lat if b_in else 0.0)
            out.append(Transaction(bus.name, what, b_out, b_in, t, every, slot))

        if ax:
            add(f"1.0 sync write, {len(ax)} {ax_name} goals", sync_write1(len(ax), ax_model.position_size), 0, 1)
        if xl:
            add(f"2.0 sync write, {len(xl)} {xl_name} goals", sync_write2(len(xl), xl_model.position_size), 0, 1)
        if xl and sync_read_xl:
            add(f"2.0 sync read, {len(xl)} {xl_name} positions", *sync_read2(len(xl), xl_model.position_size), 1)
            add("  same, with voltage and temperature", *sync_read2(len(xl), health_span(xl_model)[1]),
                health_every, "xlpos")
        if ax:
            add(f"1.0 read, one {ax_name} position (round-robin)", *read1(ax_model.position_size), 1, "other")
            add("  same, with its voltage and temperature", *read1(health_span(ax_model)[1]),
                max(health_every, len(ax)) / len(ax), "other")
        if xl and not sync_read_xl:      # often enough that a silence past the error budget is seen
            add(f"2.0 sync read, {len(xl)} {xl_name} voltage and temperature",
                *sync_read2(len(xl), voltage_span(xl_model)[1]), max(1.0, xl_read_period_s(bus) * rate), "other")
    timing = I2CTiming(board.sensors.i2c_clock_hz)
    for what, b_out, b_in, ms, every, slot in sensor_module(board).i2c_transactions(board, timing):
        out.append(Transaction("i2c", what, b_out, b_in, ms, every, slot))
    return out


def worst_tick_ms(board, sync_read_xl: bool | None = None) -> dict[str, float]:
    """Bus time of the worst tick, per bus: every-tick work plus the worst of each slot."""
    per_bus: dict[str, float] = {}
    slots: dict[tuple[str, str], float] = {}
    for t in transactions(board, sync_read_xl):
        if t.slot:
            key = (t.bus, t.slot)
            slots[key] = max(slots.get(key, 0.0), t.time_ms)
        elif t.every_ticks <= 1:
            per_bus[t.bus] = per_bus.get(t.bus, 0.0) + t.time_ms
        else:
            per_bus.setdefault(t.bus, 0.0)
    for (bus, slot), ms in slots.items():
        if slot == "xlpos":   # replaces the plain XL position sync read on its tick
            plain = next(t.time_ms for t in transactions(board, sync_read_xl)
                         if t.bus == bus and t.what.startswith("2.0 sync read") and t.what.endswith(" positions"))
            ms -= plain
        per_bus[bus] = per_bus.get(bus, 0.0) + ms
    return per_bus


def read_allowance_ms(board, sync_read_xl: bool | None = None) -> dict[str, float]:
    """Per Dynamixel bus: how long its reads may take in one tick, replies included.

    The worst tick reserves each bus's read time (its writes take no reply), and the
    period's bus share leaves a slack over the worst tick; each bus gets its reads'
    reservation plus an equal part of that slack. A reply that comes late (the tty
    layer under CPU load) is still taken within this, and the tick still fits its
    period, since the reservations and the slack together are the bus share."""
    worst = worst_tick_ms(board, sync_read_xl)
    slack = max(0.0, BUS_SHARE * 1e3 / board.loop.rate_hz - sum(worst.values()))
    dxl = [b.name for b in board.buses if b.name in worst]
    writes = dict.fromkeys(dxl, 0.0)
    for t in transactions(board, sync_read_xl):
        if t.bus in writes and t.bytes_in == 0:
            writes[t.bus] += t.time_ms
    return {b: worst[b] - writes[b] + slack / len(dxl) for b in dxl}


def max_rate_hz(board, sync_read_xl: bool | None = None) -> float:
    total_ms = sum(worst_tick_ms(board, sync_read_xl).values())
    return math.inf if total_ms <= 0 else BUS_SHARE * 1e3 / total_ms


def budget_record(board, sync_read_xl: bool | None = None) -> dict:
    """The budget as data (`polypod budget --json`)."""
    rate = board.loop.rate_hz
    worst = worst_tick_ms(board, sync_read_xl)
    mx = max_rate_hz(board, sync_read_xl)
    return {"board": board.name, "rate_hz": rate, "period_ms": 1e3 / rate,
            "transactions": [{"bus": t.bus, "what": t.what.strip(), "bytes_out": t.bytes_out, "bytes_in": t.bytes_in,
                              "time_ms": t.time_ms, "every_ticks": t.every_ticks}
                             for t in transactions(board, sync_read_xl)],
            "worst_tick_ms": worst, "worst_tick_total_ms": sum(worst.values()),
            "max_rate_hz": None if math.isinf(mx) else mx, "bus_share": BUS_SHARE,
            "read_allowance_ms": read_allowance_ms(board, sync_read_xl) if rate <= mx else None}


def budget_table(board, sync_read_xl: bool | None = None) -> str:
    rate = board.loop.rate_hz
    lines = [f"bus budget of {board.name} at loop.rate_hz = {rate:g} (period {1e3 / rate:.2f} ms)",
             f"{'bus':<5} {'transaction':<52} {'out B':>6} {'in B':>5} {'ms':>6}  how often"]
    for t in transactions(board, sync_read_xl):
        often = "every tick" if t.every_ticks <= 1 else f"1 tick in {t.every_ticks:.0f}"
        if t.slot == "other" and t.every_ticks <= 1:
            often = "every tick (the slot)"
        lines.append(f"{t.bus:<5} {t.what:<52} {t.bytes_out:>6} {t.bytes_in:>5} {t.time_ms:>6.2f}  {often}")
    worst = worst_tick_ms(board, sync_read_xl)
    total = sum(worst.values())
    for bus in board.buses:
        if bus.name in worst:
            lines.append(f"  {bus.name}: {bus.baud} baud, {bus.latency_ms:g} ms latency allowance a reply")
    lines.append(f"  i2c: {board.sensors.i2c_clock_hz / 1e3:g} kHz")
    lines.append("worst tick: " + ", ".join(f"{b} {ms:.2f} ms" for b, ms in worst.items())
                 + f" = {total:.2f} ms of a {1e3 / rate:.2f} ms period ({100 * total * rate / 1e3:.0f} %)")
    mx = max_rate_hz(board, sync_read_xl)
    lines.append(f"highest loop rate: {mx:.0f} Hz (buses at most {100 * BUS_SHARE:.0f} % of a period)")
    if rate <= mx:
        lines.append("a tick's reads may take: " + ", ".join(
            f"{b} {ms:.2f} ms" for b, ms in read_allowance_ms(board, sync_read_xl).items())
            + " (a reply later than its own timeout is still taken within this)")
    return "\n".join(lines)


def check_rate(board, sync_read_xl: bool | None = None) -> None:
    """Refuse, in one line with the numbers, a loop rate the buses cannot carry."""
    mx = max_rate_hz(board, sync_read_xl)
    rate = board.loop.rate_hz
    if rate > mx:
        worst = worst_tick_ms(board, sync_read_xl)
        total = sum(worst.values())
        raise BusBudgetError(
            f"{board.name}: loop.rate_hz = {rate:g} needs {total:.2f} ms of bus time a tick ("
            + ", ".join(f"{b} {ms:.2f} ms" for b, ms in worst.items())
            + f") but a {1e3 / rate:.2f} ms period allows {BUS_SHARE * 1e3 / rate:.2f} ms: the buses carry at most "
            f"{mx:.0f} Hz; lower loop.rate_hz or raise the baud / sensors.i2c_clock_hz (polypod budget shows the table)")
