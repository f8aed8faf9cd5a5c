"""Two amplitude controllers beyond the paper: the modes `model` and `seek`.

- `model` trusts Model 2 (firmware.contact_model): the sensed gamma at the A_v in force
  gives the rugosity R_g (Model 2 inverted), and the next A_v is the one Model 2
  says maximises gamma at that R_g. Model 1's speed band rises with gamma, so this
  also maximises the predicted speed. It is as good as Model 2 is for the robot.
- `seek` trusts nothing but the sensor: extremum seeking on the sensed gamma,
  probing A_v above and below a centre on alternate update windows and moving the
  centre up the measured slope, whichever sign the slope has.

Both clip to the board's [a_v_min, a_v_max] and hold A_v when a window has no
gamma (every sensor faulty). Angles in radians.
"""
from __future__ import annotations

import math

from polypod.firmware.amplitude import AmplitudeController

MODEL_MAX_STEP_RAD = math.radians(10.0)   # per update: a fifth of the 0..50 deg range, so a
#                                           terrain change is followed within a few cycles and
#                                           one noisy gamma cannot throw A_v across the range
MODEL_GRID_STEP_RAD = math.radians(1.0)   # candidate A_v spacing for the maximisation
SEEK_DITHER_RAD = math.radians(2.0)       # probe = centre +- this; small enough to cost little
#                                           gamma at the optimum, large enough to be measured
SEEK_STEP_RAD = math.radians(4.0)         # first move of the centre
SEEK_STEP_MIN_RAD = math.radians(0.5)     # the step halves when the slope changes sign ...
SEEK_STEP_MAX_RAD = math.radians(8.0)     # ... and grows while it keeps it (tracks a new optimum)
SEEK_GROWTH = 1.5                         # < 2 so growing back cannot undo the halving in a limit cycle


class ModelController(AmplitudeController):
    """A_v from Model 2: R_g = inverse(gamma_s, A_v in force), then argmax_A gamma(R_g, A),
    moved toward at most `max_step_rad` per update."""

    name = "model"

    def __init__(self, board, max_step_rad: float = MODEL_MAX_STEP_RAD, model=None):
        # numpy and Model 2 only for this controller: a robot walking another loads neither
        import numpy as np

        from polypod.firmware.contact_model import ContactModel
        super().__init__(board)
        self.model = model or ContactModel(board)
        self.max_step_rad = max_step_rad
        n = max(1, int(round((self.a_max_rad - self.a_min_rad) / MODEL_GRID_STEP_RAD)))
        self.candidates_rad = np.linspace(self.a_min_rad, self.a_max_rad, n + 1)
        self.r_g_estimate: float | None = None     # for telemetry
        self.target_rad: float | None = None

    def update(self, gamma, a_v_rad):
        if gamma is None:
            return a_v_rad
        self.r_g_estimate = float(self.model.invert(gamma, a_v_rad))
        self.target_rad = float(self.model.best_a_v(self.r_g_estimate, self.candidates_rad)[0])
        step = min(self.max_step_rad, max(-self.max_step_rad, self.target_rad - a_v_rad))
        return self.clip(a_v_rad + step)


class SeekController(AmplitudeController):
    """Extremum seeking on the sensed gamma.

    Probes centre + dither and centre - dither on alternate windows (each probe held
    `hold_updates` windows, the gamma of its last window measured, so a slow A_v
    blend can settle). After each pair the centre moves one step toward the probe
    with the larger gamma (the sign of the measured slope, its size unused: gamma's
    scale differs with the terrain); the step halves when the sign flips and
    grows by SEEK_GROWTH while it repeats, within [step_min, step_max]. A difference within
    `deadband` moves nothing. Probes are clipped to the limits, so at a limit the
    slope is measured one-sided.
    """

    name = "seek"

    def __init__(self, board, dither_rad: float = SEEK_DITHER_RAD, step_rad: float = SEEK_STEP_RAD,
                 step_min_rad: float = SEEK_STEP_MIN_RAD, step_max_rad: float = SEEK_STEP_MAX_RAD,
                 hold_updates: int = 1, deadband: float = 0.0):
        super().__init__(board)
        if not dither_rad > 0 or hold_updates < 1 or not 0 < step_min_rad <= step_rad <= step_max_rad:
            raise ValueError("seek: need dither > 0, hold >= 1 and 0 < step_min <= step <= step_max")
        self.dither_rad, self.step_rad = dither_rad, step_rad
        self.step_min_rad, self.step_max_rad = step_min_rad, step_max_rad
        self.hold, self.deadband = hold_updates, deadband
        self.centre_rad = self.clip(self.start_rad)
        self._plus = True             # the probe in force is centre + dither
        self._held = 0
        self._gamma_plus: float | None = None
        self._last_sign = 0

    def _probe(self, plus: bool) -> float:
        return self.clip(self.centre_rad + (self.dither_rad if plus else -self.dither_rad))

    def initial_rad(self) -> float:
        return self._probe(True)

    def update(self, gamma, a_v_rad):
        if gamma is None:
            return a_v_rad
        self._held += 1
        if self._held < self.hold:
            return self._probe(self._plus)
        self._held = 0
        if self._plus:
            self._gamma_plus = gamma
            self._plus = False
            return self._probe(False)
        a_plus, a_minus = self._probe(True), self._probe(False)
        diff = self._gamma_plus - gamma
        if abs(diff) > self.deadband and a_plus > a_minus:
            sign = 1 if diff > 0 else -1
            if self._last_sign and sign != self._last_sign:
                self.step_rad = max(self.step_min_rad, 0.5 * self.step_rad)
            elif self._last_sign:
                self.step_rad = min(self.step_max_rad, SEEK_GROWTH * self.step_rad)
            self._last_sign = sign
            self.centre_rad = self.clip(self.centre_rad + sign * self.step_rad)
        self._plus = True
        return self._probe(True)

