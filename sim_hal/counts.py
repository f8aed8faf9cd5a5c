"""MPR121-like filtered counts of a toe sensor, from the load on the toe.

Shared by both simulators, so their sensors look alike to the firmware. The paper's
toe has "a slight range of linear motion": unloaded it reads high (suspended > 200
counts), pressed fully home it reads low (grounded < 5). Between, the reading follows
how far the toe is pressed, which we take as linear in its load up to the load that
presses it fully home (`full_load_n`), so a toe carrying little weight (a folded leg
leaning on its rubber band) reads like a light touch, between the two. The firmware
decides contact from these counts with `hal.interfaces.contact_state`, never here.

Noise is seeded Gaussian, drawn in blocks (cheap per reading, same stream for the
same seed), rounded to whole counts and kept in the chip's 10-bit range.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

COUNTS_MAX = 1023          # MPR121 filtered data is 10 bits
_BLOCK = 4096              # noise samples drawn at a time


@dataclass(frozen=True)
class ToeSensor:
    """The one toe-sensor parameter set both simulators start from."""
    suspended_counts: float = 220.0   # paper: suspended reads > 200
    grounded_counts: float = 3.0      # paper: grounded reads < 5
    noise_counts: float = 1.5         # ASSUMPTION: filtered-data noise, counts (1 sigma)


TOE_SENSOR = ToeSensor()


class ToeCounts:
    def __init__(self, suspended_counts: float, grounded_counts: float, noise_counts: float, seed: int):
        self.suspended = float(suspended_counts)
        self.span = float(suspended_counts) - float(grounded_counts)
        self.noise = float(noise_counts)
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
        return 0 if c < 0 else (COUNTS_MAX if c > COUNTS_MAX else c)

    def read_all(self, loads_n, full_load_n: float) -> list[int]:
        """`read` for every toe at once (the same noise stream, in order)."""
        n = len(loads_n)
        if self._i + n > len(self._buf):
            self._buf = self._buf[self._i:] + self._rng.standard_normal(_BLOCK).tolist()
            self._i = 0
        noise = self._buf[self._i:self._i + n]
        self._i += n
        top, span, sd, inv = self.suspended, self.span, self.noise, 1.0 / full_load_n
        out = []
        for load, z in zip(loads_n, noise):
            f = load * inv if load > 0.0 else 0.0
            c = round(top - span * (f if f < 1.0 else 1.0) + sd * z)
            out.append(0 if c < 0 else (COUNTS_MAX if c > COUNTS_MAX else c))
        return out
