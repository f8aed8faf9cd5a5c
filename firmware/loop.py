"""Fixed-rate scheduling on absolute deadlines of the HAL's monotonic clock.

Tick k is due at t0 + k T. When a tick overruns past the next deadline, the periods
it covered are skipped and counted (never caught up in a burst: the next tick is the
first deadline still ahead). Lateness (how long after its deadline a tick starts, on
the wall clock, as the clock's `sleep_until` reports it; none on a virtual clock, where
it could never be anything but 0) and compute time are kept per statistics window (a
gait cycle) for telemetry.

On the wall clock the loop also knows, tick by tick, whether it keeps its rate now
(`losing_rate`): a device that blocks it (a hanging I2C bus, a USB adapter that stops
answering) makes ticks cover many periods, and a loop that walks on at a fraction of
its rate walks the gait wrong. The firmware stops safely on it, and feeds the
supervisor's watchdog only while the rate is kept.
"""
from __future__ import annotations

import math
import time
from collections import deque


class RateFault(RuntimeError):
    """The loop cannot keep its rate (a device blocking it): a safe stop. `source` "loop"."""

    source = "loop"


def percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return 0.0
    k = min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))
    return sorted_values[k]


class FixedRate:
    def __init__(self, clock, period_s: float, window_s: float = 2.0):
        """`window_s`: how far back `losing_rate` looks."""
        self.clock = clock
        self.period_s = period_s
        self._window = max(1, round(window_s / period_s))    # in deadlines
        self.t0 = 0.0
        self.k = 0
        self.ticks = 0
        self.missed = 0       # periods skipped, in total
        self.overruns = 0     # ticks that ran past their next deadline, in total
        self.longest_stall_s = 0.0   # the most periods one overrun skipped, as time
        self.on_wall_clock = False   # the clock reported lateness: the loop kept real time, or did not
        self._lateness: list[float] = []
        self._compute: list[float] = []
        self._window_missed = 0
        self._window_overruns = 0
        self.late_s: float | None = None   # the running tick's lateness (None on a virtual clock)
        self._recent: deque = deque()      # (deadlines covered, of them missed) of the last ticks
        self._recent_deadlines = 0
        self._recent_missed = 0
        self.last_stall_s = 0.0            # what the last tick skipped, as time

    def start(self) -> float:
        """Tick 0 is due now; returns its deadline."""
        self.t0 = self.clock.now_s()
        self.first_tick_unix_s = time.time()
        self.k = 0
        self._tick_start = self.t0
        return self.t0

    def wait(self) -> int:
        """End the current tick, sleep until the next due deadline; returns periods skipped."""
        clock, T = self.clock, self.period_s
        now = clock.now_s()
        self._compute.append(now - self._tick_start)
        self.ticks += 1
        nxt = self.k + 1
        skipped = 0
        if now > self.t0 + nxt * T:
            # the first deadline strictly ahead of now
            ahead = math.floor((now - self.t0) / T) + 1
            skipped = ahead - nxt
            nxt = ahead
            self.overruns += 1
            self._window_overruns += 1
            self.missed += skipped
            self._window_missed += skipped
            self.longest_stall_s = max(self.longest_stall_s, skipped * T)
        self._remember(1 + skipped, skipped)
        self.k = nxt
        due = self.t0 + nxt * T
        late_s = self.late_s = clock.sleep_until(due)
        self._tick_start = clock.now_s()
        if late_s is not None:
            self._lateness.append(late_s)
            self.on_wall_clock = True
        return skipped

    def _remember(self, deadlines: int, missed: int) -> None:
        """The last ticks' deadlines and misses, as far back as the window (no list grows)."""
        self.last_stall_s = missed * self.period_s
        self._recent.append((deadlines, missed))
        self._recent_deadlines += deadlines
        self._recent_missed += missed
        while self._recent_deadlines - self._recent[0][0] >= self._window:
            d, m = self._recent.popleft()
            self._recent_deadlines -= d
            self._recent_missed -= m

    def losing_rate(self, max_stall_s: float, max_missed_share: float) -> str | None:
        """On the wall clock: why the loop does not keep its rate now (the last tick
        skipped `max_stall_s` or more, or that share of the window's deadlines was
        missed), else None. A virtual clock keeps its rate by definition."""
        if not self.on_wall_clock:
            return None
        if self.last_stall_s >= max_stall_s:
            return f"one tick took {self.last_stall_s:.2f} s ({round(self.last_stall_s / self.period_s)} periods)"
        if self._recent_missed >= max_missed_share * self._window:
            return (f"it missed {self._recent_missed} of its last {self._recent_deadlines} periods "
                    f"({100 * self._recent_missed / self._recent_deadlines:.0f} %)")
        return None

    def kept_rate(self, max_stall_s: float, max_missed_share: float) -> str | None:
        """None when the loop kept its rate; else why not (a device blocked it for
        `max_stall_s` or more at once, or it missed that share of its deadlines)."""
        deadlines = self.ticks + self.missed
        if not (self.on_wall_clock and self.missed and deadlines):
            return None
        share = self.missed / deadlines
        if self.longest_stall_s < max_stall_s and share < max_missed_share:
            return None
        return (f"the loop missed {self.missed} of {deadlines} periods ({100 * share:.1f} %), the longest stall "
                f"{self.longest_stall_s:.2f} s: it did not keep its rate")

    def window_stats(self) -> dict:
        """Loop statistics since the last call (ms), then a new window. Lateness is None
        (n/a) on a virtual clock."""
        late = sorted(self._lateness)
        comp = sorted(self._compute)
        out = {
            "ticks": len(comp),
            "lateness_ms": {"p50": 1e3 * percentile(late, 0.5), "p99": 1e3 * percentile(late, 0.99),
                            "max": 1e3 * late[-1]} if late else {"p50": None, "p99": None, "max": None},
            "compute_ms": {"p50": 1e3 * percentile(comp, 0.5), "p99": 1e3 * percentile(comp, 0.99),
                           "max": 1e3 * (comp[-1] if comp else 0.0)},
            "overruns": self._window_overruns,
            "missed_periods": self._window_missed,
        }
        self._lateness, self._compute = [], []
        self._window_missed = self._window_overruns = 0
        return out
