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
    clock.sleep_until = lambda d: (clock.deadlines.append(d), setattr(clock, "t", d + next(lates)))
    loop = FixedRate(clock, 0.01)
    loop.start()
    for _ in range(4):
        loop.wait()
    s = loop.window_stats()
    # lateness samples: 0 (tick 0), 1, 2, 3, 4 ms
    assert s["lateness_ms"]["p50"] == pytest.approx(2.0)
    assert s["lateness_ms"]["max"] == pytest.approx(4.0)


def test_percentile_nearest_rank():
    assert percentile([1, 2, 3, 4], 0.5) == 2
    assert percentile(list(range(1, 101)), 0.99) == 99
    assert percentile([], 0.5) == 0.0
