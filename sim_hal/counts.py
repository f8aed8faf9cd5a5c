"""The counts of a toe sensor, from the load on the toe: the board's toe sensor's model.

Shared by both simulators, so their sensors look alike to the firmware. The levels are
the toe sensor's catalogue record's (`polypod.boards.sensors`): the paper's capacitive
toe, with "a slight range of linear motion", reads high unloaded (suspended > 200
counts) and low pressed fully home (grounded < 5); a force-sensing resistor reads low
unloaded and high loaded. Between, the reading follows how far the toe is pressed,
which we take as linear in its load up to the load that presses it fully home
(`full_load_n`), so a toe carrying little weight (a folded leg leaning on its rubber
band) reads like a light touch, between the two. The firmware decides contact from
these counts with `hal.interfaces.contact_state` and the sensor's polarity, never here.

Noise is seeded Gaussian, drawn in blocks (cheap per reading, same stream for the
same seed), rounded to whole counts and kept in the sensor's range (0..counts_max).
"""
from __future__ import annotations

import numpy as np

_BLOCK = 4096              # noise samples drawn at a time


class ToeCounts:
    def __init__(self, suspended_counts: float, grounded_counts: float, noise_counts: float, seed: int,
                 counts_max: int = 1023):
        self.suspended = float(suspended_counts)
        self.span = float(suspended_counts) - float(grounded_counts)
        self.noise = float(noise_counts)
        self.counts_max = int(counts_max)
        self._rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x70E5])
        self._buf: list[float] = []
        self._i = 0

    def _normal(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(_BLOCK).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v

    def level(self, load_n: float, full_load_n: float) -> float:
        """Noise-free counts of a toe carrying `load_n` (full_load_n presses it home)."""
        f = load_n / full_load_n if load_n > 0.0 else 0.0
        return self.suspended - self.span * (f if f < 1.0 else 1.0)

    def read(self, load_n: float, full_load_n: float) -> int:
        c = round(self.level(load_n, full_load_n) + self.noise * self._normal())
        return 0 if c < 0 else (self.counts_max if c > self.counts_max else c)

    def read_all(self, loads_n, full_load_n: float) -> list[int]:
        """`read` for every toe at once (the same noise stream, in order)."""
        n = len(loads_n)
        if self._i + n > len(self._buf):
            self._buf = self._buf[self._i:] + self._rng.standard_normal(_BLOCK).tolist()
            self._i = 0
        noise = self._buf[self._i:self._i + n]
        self._i += n
        top, span, sd, inv, cmax = self.suspended, self.span, self.noise, 1.0 / full_load_n, self.counts_max
        out = []
        for load, z in zip(loads_n, noise):
            f = load * inv if load > 0.0 else 0.0
            c = round(top - span * (f if f < 1.0 else 1.0) + sd * z)
            out.append(0 if c < 0 else (cmax if c > cmax else c))
        return out


def counts_model(board, seed: int, unloaded: float | None = None, loaded: float | None = None,
                 noise: float | None = None) -> ToeCounts:
    """The counts model of the board's toe sensor: its catalogue record's levels and noise,
    each unless a simulator's parameters set it (None: the sensor's)."""
    m = board.sensors.model
    pick = lambda own, record: record if own is None else own  # noqa: E731
    return ToeCounts(pick(unloaded, m.unloaded_counts), pick(loaded, m.loaded_counts),
                     pick(noise, m.noise_counts), seed, m.counts_max)
