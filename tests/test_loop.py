"""Fixed-rate loop on an injected clock: absolute deadlines, skipped periods."""
import random

import pytest

from polypod.firmware.loop import FixedRate, percentile


class JitterClock:
    """Sleeps return late by a random jitter; compute time is added by the test."""

    def __init__(self, seed):
        self.t = 100.0
        self.rng = random.Random(seed)
        self.deadlines = []

    def now_s(self):
        return self.t

    def sleep_until(self, d):
        self.deadlines.append(d)
        self.t = max(self.t, d) + self.rng.uniform(0, 0.002)
        return self.t - d          # a wall clock: how late it woke

    def compute(self, s):
        self.t += s


def test_every_deadline_is_t0_plus_k_period_over_10000_ticks():
    clock = JitterClock(1)
    loop = FixedRate(clock, 0.01)
    t0 = loop.start()
    for _ in range(10000):
        clock.compute(clock.rng.uniform(0, 0.006))   # with up to 2 ms late wake-ups: never overruns
        loop.wait()
    assert loop.missed == 0 and loop.overruns == 0
    assert len(clock.deadlines) == 10000
    for k, d in enumerate(clock.deadlines, start=1):
        assert d == t0 + k * 0.01    # absolute, no drift from accumulated jitter


def test_overrun_skips_and_counts_never_bursts():
    clock = JitterClock(2)
    clock.rng = random.Random(0)
    clock.rng.uniform = lambda a, b: 0.0       # exact wake-ups for hand-computed deadlines
    loop = FixedRate(clock, 0.01)
    t0 = loop.start()
    clock.compute(0.001)
    loop.wait()                                # tick 1 due at t0 + 0.01
    clock.compute(0.035)                       # tick 1 runs 35 ms: deadlines 2, 3, 4 pass
    skipped = loop.wait()
    assert skipped == 3
    assert clock.deadlines[-1] == pytest.approx(t0 + 0.05)   # the first deadline still ahead
    assert loop.missed == 3 and loop.overruns == 1
    clock.compute(0.001)
    assert loop.wait() == 0
    assert clock.deadlines[-1] == pytest.approx(t0 + 0.06)
    stats = loop.window_stats()
    assert stats["overruns"] == 1 and stats["missed_periods"] == 3 and stats["ticks"] == 3
    assert loop.window_stats()["overruns"] == 0                # a new window


def test_lateness_statistics():
    clock = JitterClock(3)
    lates = iter([0.001, 0.002, 0.003, 0.004])

    def sleep_until(d):
        clock.t = d + next(lates)
        return clock.t - d
    clock.sleep_until = sleep_until
    loop = FixedRate(clock, 0.01)
    loop.start()
    for _ in range(4):
        loop.wait()
    s = loop.window_stats()
    # lateness samples of ticks 1..4: 1, 2, 3, 4 ms (nearest rank: p50 is the 2nd)
    assert s["lateness_ms"] == {"p50": pytest.approx(2.0), "p99": pytest.approx(4.0), "max": pytest.approx(4.0)}


def test_a_virtual_clock_has_no_lateness_to_report():
    from polypod.hal.loopback import ManualClock
    clock = ManualClock(5.0)          # sleep_until returns None: time is virtual
    loop = FixedRate(clock, 0.01)
    loop.start()
    for _ in range(10):
        loop.wait()
    s = loop.window_stats()
    assert s["ticks"] == 10 and s["lateness_ms"] == {"p50": None, "p99": None, "max": None}


def test_a_paced_virtual_clock_reports_wall_lateness(monkeypatch):
    """--realtime: the simulator's clock is paced to the wall; a wake-up 3 ms late on
    the wall clock is 3 ms late, though virtual time is exact."""
    from polypod.sim import clock as sim_clock
    wall = {"t": 1000.0}
    monkeypatch.setattr(sim_clock.time, "monotonic", lambda: wall["t"])
    monkeypatch.setattr(sim_clock.time, "sleep", lambda s: wall.__setitem__("t", wall["t"] + s + 0.003))
    clock = sim_clock.VirtualClock(lambda a, b: None, realtime=True)
    assert clock.sleep_until(0.01) == pytest.approx(0.003)      # slept 10 ms, woke 3 ms after
    wall["t"] += 0.05                                          # the simulator took 50 ms of wall time
    assert clock.sleep_until(0.02) == pytest.approx(0.043)      # no sleep: 43 ms behind
    assert sim_clock.VirtualClock(lambda a, b: None).sleep_until(0.01) is None


def test_percentile_nearest_rank():
    assert percentile([1, 2, 3, 4], 0.5) == 2
    assert percentile(list(range(1, 101)), 0.99) == 99
    assert percentile([], 0.5) == 0.0


def test_a_loop_that_stalled_or_missed_its_deadlines_did_not_keep_its_rate():
    clock = JitterClock(4)
    clock.rng.uniform = lambda a, b: 0.0
    loop = FixedRate(clock, 0.01)
    loop.start()
    for _ in range(100):
        loop.wait()
    assert loop.kept_rate(0.5, 0.05) is None
    clock.compute(0.6)                       # a transfer that blocked 600 ms: 60 periods skipped
    loop.wait()
    assert loop.missed == 59 and loop.longest_stall_s == pytest.approx(0.59)
    assert loop.kept_rate(0.5, 0.5) == ("the loop missed 59 of 160 periods (36.9 %), the longest stall 0.59 s: "
                                        "it did not keep its rate")
    assert loop.kept_rate(1.0, 0.5) is None   # under both limits
    many = FixedRate(clock, 0.01)              # 25 ms ticks: each covers 3 deadlines, 2 of them missed
    many.start()
    for _ in range(60):
        clock.compute(0.025)
        many.wait()
    assert many.longest_stall_s == pytest.approx(0.02) and many.kept_rate(0.5, 0.05).startswith("the loop missed 120 of 180 periods (66.7 %)")


def test_a_virtual_clock_always_keeps_its_rate():
    from polypod.hal.loopback import ManualClock
    clock = ManualClock()
    loop = FixedRate(clock, 0.01)
    loop.start()
    clock.advance(2.0)                         # compute that took 2 s of virtual time
    loop.wait()
    assert loop.missed == 200 and loop.kept_rate(0.5, 0.05) is None     # deadlines 1..200 passed


def test_a_loop_knows_tick_by_tick_when_it_loses_its_rate():
    clock = JitterClock(5)
    clock.rng.uniform = lambda a, b: 0.0
    loop = FixedRate(clock, 0.01, window_s=2.0)           # 200 deadlines back
    loop.start()
    for _ in range(300):
        loop.wait()
    assert loop.losing_rate(0.5, 0.2) is None
    for _ in range(10):                                    # 10 ticks of 25 ms: 2 periods missed each
        clock.compute(0.025)
        loop.wait()
    assert loop.losing_rate(0.5, 0.2) is None              # 20 missed of the last 200: 10 %
    for _ in range(10):
        clock.compute(0.025)
        loop.wait()
    # 40 missed of the window (the 200 deadlines back, 20 ticks of 3): a fifth
    assert loop.losing_rate(0.5, 0.2) == "it missed 40 of its last 200 periods (20 %)"
    for _ in range(200):                                   # two seconds at its rate again: the window forgets
        loop.wait()
    assert loop.losing_rate(0.5, 0.2) is None and len(loop._recent) <= 200
    clock.compute(0.555)                                   # one transfer that blocked 555 ms: 55 periods
    loop.wait()
    assert loop.losing_rate(0.5, 0.2) == "one tick took 0.55 s (55 periods)"
    virtual = FixedRate(__import__("polypod.hal.loopback", fromlist=["ManualClock"]).ManualClock(), 0.01)
    virtual.start()
    virtual.clock.advance(3.0)
    virtual.wait()
    assert virtual.losing_rate(0.5, 0.2) is None           # a simulator's clock owns time
