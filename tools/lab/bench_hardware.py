"""Hardware-backend figures for `polypod bench`: the real Dynamixel backend over the
real dynamixel-sdk and a pseudo-terminal to the servo emulator (polypod.emulators), side
by side with one write-with-reply per servo on the same emulator, in one run.

Benchmarks, never test assertions. Bytes are counted where the emulator receives
them; wire times at the board's baud come from hal.budget (a pty has no baud).
"""
from __future__ import annotations

import math
import os
import statistics
import time

from polypod import boards
from polypod.boards.servos import MODELS

TICKS = 300


class _Clock:
    """Budgets and health periods on a virtual tick clock; compute measured for real."""

    def __init__(self, rate_hz: float):
        self.t, self.dt = 0.0, 1.0 / rate_hz

    def now_s(self) -> float:
        return self.t

    def sleep_until(self, deadline_s: float) -> None:
        self.t = max(self.t, deadline_s)


def _pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(q * len(s)) - 1))]


def _emulator():
    from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
    return DynamixelEmulator, servos_for_board


def _board_on(board, device: str):
    """The board on the emulator's pty, with the emulator's reply allowance (a Python
    thread on a shared machine: a reply late by a scheduling slice is not a lost servo)."""
    import dataclasses
    from polypod.emulators.robot import EMULATED_LATENCY_MS
    buses = tuple(dataclasses.replace(b, device=device, latency_ms=max(b.latency_ms, EMULATED_LATENCY_MS))
                  for b in board.buses)
    return dataclasses.replace(board, buses=buses)


def _per_tick_minimum(board) -> tuple[float, float]:
    """(goals only, goals + the reads the backend must make) in bytes out a tick, from the budget."""
    from polypod.hal.budget import transactions
    goals = every = 0.0
    slot_plain = slot_extra = 0.0
    for t in transactions(board):
        if "sync write" in t.what:
            goals += t.bytes_out
        elif t.slot == "other" and t.every_ticks <= 1:
            slot_plain = t.bytes_out
        elif t.slot == "other" and "XL430" in t.what:
            slot_extra += (t.bytes_out - slot_plain) / t.every_ticks   # replaces one AX read request
        elif t.bus != "i2c" and t.every_ticks <= 1:
            every += t.bytes_out
    return goals, goals + every + slot_plain + slot_extra


def run(board_name: str) -> list[str]:
    from polypod.firmware.gait import Gait
    from polypod.hal.budget import max_rate_hz, worst_tick_ms
    from polypod.hal.dynamixel import DynamixelJoints
    from polypod.hal.dynamixel_table import joint_to_ticks
    DynamixelEmulator, servos_for_board = _emulator()

    base = boards.load_board(board_name)
    lines = []
    gait = Gait(base)
    goals, stance = [0.0] * len(base.joints), [False] * len(base.legs)
    with DynamixelEmulator(servos_for_board(base)) as emu:
        board = _board_on(base, emu.path)
        clock = _Clock(board.loop.rate_hz)
        j = DynamixelJoints(board, clock, lambda *a, **k: None)
        j.configure()
        j.activate()
        j.read()
        port = j.buses[0].port
        try:
            # ---- the backend: one tick = read() + gait + write()
            emu.drain()
            b0, n0 = emu.bytes_received, len(emu.log)
            tick_s, write_s = [], []
            for k in range(TICKS):
                clock.t = (k + 1) * clock.dt
                t0 = time.perf_counter()
                j.read()
                t1 = time.perf_counter()
                gait.sample(clock.t, math.radians(10.0), goals, stance)
                j.write(goals)
                t2 = time.perf_counter()
                tick_s.append(t2 - t0)
                write_s.append(t2 - t1)
            emu.drain()
            ours_bytes = (emu.bytes_received - b0) / TICKS
            log = emu.log[n0:]
            sync = sum(1 for e in log if e[2] == "sync_write") / TICKS
            other = (len(log) - sum(1 for e in log if e[2] == "sync_write")) / TICKS

            # ---- the same goals, one write-with-reply per servo
            emu.drain()
            b0, n0 = emu.bytes_received, len(emu.log)
            naive_s = []
            naive_ticks = 60
            goal_items = [MODELS[jt.model].role("goal") for jt in board.joints]
            for k in range(naive_ticks):
                gait.sample((k + 1) * clock.dt, math.radians(10.0), goals, stance)
                t0 = time.perf_counter()
                for jt, g, goal in zip(board.joints, goals, goal_items):
                    ticks, _ = joint_to_ticks(jt, g)
                    port.write(jt.id, MODELS[jt.model].protocol, goal.addr, goal.size, ticks)
                naive_s.append(time.perf_counter() - t0)
            emu.drain()
            naive_bytes = (emu.bytes_received - b0) / naive_ticks
            naive_tx = (len(emu.log) - n0) / naive_ticks

            # ---- compute only: gait + packet building, the port's write a no-op
            ser = port.port.ser

            class _Null:                 # the port's descriptor is /dev/null's
                fd = os.open(os.devnull, os.O_WRONLY)

                def write(self, data):
                    return len(data)
            port.port.ser = _Null()
            comp_s = []
            for k in range(2000):
                t0 = time.perf_counter()
                gait.sample(k * clock.dt, math.radians(10.0), goals, stance)
                j.write(goals)
                comp_s.append(time.perf_counter() - t0)
            port.port.ser = ser
            os.close(_Null.fd)
        finally:
            j.deactivate()
            j.close()

    g_min, all_min = _per_tick_minimum(base)
    worst = worst_tick_ms(base)
    med = statistics.median
    lines.append(f"{base.name}, {len(base.joints)} servos, per tick: bytes written {ours_bytes:.1f} "
                 f"(minimum {all_min:.1f}: ratio {ours_bytes / all_min:.3f}, target <= 1.05; goals alone {g_min:.0f}) "
                 f"vs {naive_bytes:.0f} with one write-with-reply per servo")
    lines.append(f"transactions per tick: {sync:.2f} sync writes + {other:.2f} other (target 2 + <= 1) "
                 f"vs {naive_tx:.0f} round trips with one write-with-reply per servo")
    lines.append(f"tick on the emulator (pty): write phase median {med(write_s) * 1e6:.0f} us vs "
                 f"{med(naive_s) * 1e3:.2f} ms one write-with-reply per servo (ratio {med(naive_s) / med(write_s):.0f}x, "
                 f"target >= 100x); whole tick with its one read median {med(tick_s) * 1e3:.2f} ms "
                 f"(ratio {med(naive_s) / med(tick_s):.0f}x)")
    # the same comparison on a real wire: wire time at the baud, the latency allowance per reply
    bus = base.buses[0]
    ms_per_byte = 10.0 / bus.baud * 1e3
    n_ax = sum(1 for jt in base.joints if MODELS[jt.model].protocol == 1)
    n_xl = len(base.joints) - n_ax
    naive_wire = ((9 + 6) * n_ax + (16 + 11) * n_xl) * ms_per_byte + len(base.joints) * bus.latency_ms
    ours_wire = ((8 + 3 * n_ax) + (14 + 5 * n_xl)) * ms_per_byte
    lines.append(f"on the wire at {bus.baud / 1e6:g} Mbps, {bus.latency_ms:g} ms latency a reply (modelled): "
                 f"sync writes {ours_wire:.2f} ms vs {naive_wire:.1f} ms one write-with-reply per servo "
                 f"(ratio {naive_wire / ours_wire:.0f}x); whole tick {ours_wire + 16 * ms_per_byte + bus.latency_ms:.2f} ms")
    lines.append(f"tick compute, gait + packet building (no I/O): median {med(comp_s) * 1e6:.0f} us, "
                 f"p99 {_pct(comp_s, 0.99) * 1e6:.0f} us (target median <= 150 us)")
    lines.append(f"bus budget at {base.buses[0].baud / 1e6:g} Mbps: worst tick "
                 + ", ".join(f"{b} {ms:.2f} ms" for b, ms in worst.items())
                 + f"; highest loop rate {max_rate_hz(base):.0f} Hz")
    return lines


if __name__ == "__main__":
    import sys
    for line in run(sys.argv[1] if len(sys.argv) > 1 else "centipede12"):
        print(line)
