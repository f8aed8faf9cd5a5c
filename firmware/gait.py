"""The paper's travelling-wave gait as pure functions over all modules at once.

Equations and sign conventions: `CONVENTIONS.md` beside this file ("Gait", "Sign conventions"). Per module i
(1..N from the head), with lag_i = 2 pi xi (i - 1) / N:

    body_yaw_i   = Theta_body cos(tau_b - lag_i)                       lateral wave
    body_pitch_i = A_v cos(2 tau_b - 2 lag_i + vertical_phase)         vertical wave
    leg_yaw_i    = theta_leg,l(tau_c - lag_i)      (theta_r = -theta_l at D = 0.5)
    leg_lift_i   = +L while the left leg swings, -L while the right swings, 0 both down

with tau_b = 2 pi t / period and tau_c = tau_b - (xi / N + 1/2) pi. Plain arithmetic:
for a handful of modules it beats numpy per tick (measured by `polypod bench`).
`Gait.grid` is the same law over a grid of times and modules (numpy), the one the
paper's models and the bench use: a test holds it equal to `sample` at random times.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from polypod.boards import ROLES

TWO_PI = 2.0 * math.pi
BODY_YAW, BODY_PITCH, LEG_YAW, LEG_LIFT = range(4)
assert ROLES == ("body_yaw", "body_pitch", "leg_yaw", "leg_lift")


def leg_angle(phase_rad: float, duty: float, amplitude_rad: float) -> float:
    """theta_leg,l at contact phase `phase_rad` in [0, 2 pi): +Theta at touch-down."""
    if phase_rad < TWO_PI * duty:
        return amplitude_rad * math.cos(phase_rad / (2.0 * duty))
    return -amplitude_rad * math.cos((phase_rad - TWO_PI * duty) / (2.0 * (1.0 - duty)))


def coordination_offset_rad(xi: float, n: int) -> float:
    """tau_b - tau_c = (xi / n + 1/2) pi, the paper's best body-leg coordination."""
    return (xi / n + 0.5) * math.pi


class Gait:
    """Joint targets and ideal stance of every leg at a time, for one board."""

    def __init__(self, board, coordination_shift_rad: float = 0.0):
        g = board.gait
        self.modules = board.modules
        self.period_s = g.period_s
        self.duty_factor = g.duty_factor
        self.body_amplitude_rad = g.body_amplitude_rad
        self.leg_amplitude_rad = g.leg_amplitude_rad
        self.lift_rad = g.lift_angle_rad
        self.vertical_phase_rad = g.vertical_phase_rad
        self.omega_rad_s = TWO_PI / g.period_s                      # body phase rate, rad/s
        self.lift_lead_rad = self.omega_rad_s * g.lift_lead_s
        # coordination_shift_rad exists for experiments (e.g. the pi-shifted control)
        self.coordination_rad = coordination_offset_rad(g.xi, self.modules) + coordination_shift_rad
        self.lags_rad = [TWO_PI * g.xi * k / self.modules for k in range(self.modules)]

    def sample(self, t_s: float, a_v_rad: float, out: list[float], stance: list[bool]) -> None:
        """Fill `out` (4N joint targets, board joint order) and `stance` (2N legs, L then R)."""
        tau_b = self.omega_rad_s * t_s
        tau_c = tau_b - self.coordination_rad
        n, duty, two_pi_d = self.modules, self.duty_factor, TWO_PI * self.duty_factor
        cos, lag_of = math.cos, self.lags_rad
        for k in range(n):
            lag = lag_of[k]
            j = 4 * k
            out[j] = self.body_amplitude_rad * cos(tau_b - lag)
            out[j + 1] = a_v_rad * cos(2.0 * (tau_b - lag) + self.vertical_phase_rad)
            ph_l = (tau_c - lag) % TWO_PI
            if ph_l >= TWO_PI:       # float % can return the modulus itself for -tiny
                ph_l = 0.0
            out[j + 2] = leg_angle(ph_l, duty, self.leg_amplitude_rad)
            # not (ph_l + pi) % 2 pi: that rounds to 0 at the boundary and puts both legs in stance
            ph_r = ph_l + math.pi if ph_l < math.pi else ph_l - math.pi
            stance[k] = ph_l < two_pi_d
            stance[n + k] = ph_r < two_pi_d
            if self.lift_lead_rad:
                swing_l = (ph_l + self.lift_lead_rad) % TWO_PI >= two_pi_d
                swing_r = (ph_r + self.lift_lead_rad) % TWO_PI >= two_pi_d
            else:
                swing_l, swing_r = not stance[k], not stance[n + k]
            # one cable motor: it can lift one leg of the pair, never both
            out[j + 3] = self.lift_rad if swing_l and not swing_r else (-self.lift_rad if swing_r and not swing_l else 0.0)

    def grid(self, t_s, a_v_rad: float = 0.0) -> "GaitGrid":
        """The law over times x modules: `t_s` broadcasts against the module axis (last,
        N long): t[:, None] for one time axis, or an (..., N) array of each module's own
        times. Every field is (..., N); the right legs' angle is positive toward the head."""
        import numpy as np
        t = np.asarray(t_s, dtype=float)
        tau_b = self.omega_rad_s * t
        rel = tau_b - np.asarray(self.lags_rad)                    # tau_b - lag_i
        ph_l = np.mod(rel - self.coordination_rad, TWO_PI)
        ph_l = np.where(ph_l >= TWO_PI, 0.0, ph_l)
        ph_r = np.where(ph_l < math.pi, ph_l + math.pi, ph_l - math.pi)
        d = self.duty_factor
        stance_l, stance_r = ph_l < TWO_PI * d, ph_r < TWO_PI * d
        if self.lift_lead_rad:
            swing_l = np.mod(ph_l + self.lift_lead_rad, TWO_PI) >= TWO_PI * d
            swing_r = np.mod(ph_r + self.lift_lead_rad, TWO_PI) >= TWO_PI * d
        else:
            swing_l, swing_r = ~stance_l, ~stance_r
        lift = np.where(swing_l & ~swing_r, self.lift_rad, np.where(swing_r & ~swing_l, -self.lift_rad, 0.0))
        return GaitGrid(phase_l_rad=ph_l, phase_r_rad=ph_r,
                        body_yaw_rad=self.body_amplitude_rad * np.cos(rel),
                        body_pitch_rad=a_v_rad * np.cos(2.0 * rel + self.vertical_phase_rad),
                        leg_yaw_rad=_leg_angle_np(ph_l, d, self.leg_amplitude_rad),
                        right_leg_rad=_leg_angle_np(ph_r, d, self.leg_amplitude_rad),
                        leg_lift_rad=lift, stance_l=stance_l, stance_r=stance_r)

    def targets(self, t_s: float, a_v_rad: float) -> tuple[list[float], list[bool]]:
        out, stance = [0.0] * (4 * self.modules), [False] * (2 * self.modules)
        self.sample(t_s, a_v_rad, out, stance)
        return out, stance

    def right_leg_angle(self, t_s: float, module: int) -> float:
        """theta_leg,r = theta_leg,l(tau_c + pi) of module 1..N (positive toward the head)."""
        ph = (self.omega_rad_s * t_s - self.coordination_rad - self.lags_rad[module - 1] + math.pi) % TWO_PI
        return leg_angle(ph, self.duty_factor, self.leg_amplitude_rad)


@dataclass(frozen=True)
class GaitGrid:
    """`Gait.grid`: every field an array over (..., modules)."""
    phase_l_rad: object        # each left leg's contact phase, [0, 2 pi): stance below 2 pi D
    phase_r_rad: object        # the right leg's: pi ahead
    body_yaw_rad: object
    body_pitch_rad: object
    leg_yaw_rad: object        # the shoulder joint: theta_leg,l
    right_leg_rad: object      # theta_leg,r, positive toward the head (= -leg_yaw at D = 0.5)
    leg_lift_rad: object
    stance_l: object
    stance_r: object

    def joints(self):
        """The 4N joint targets in board joint order, (..., 4N)."""
        import numpy as np
        return np.stack([self.body_yaw_rad, self.body_pitch_rad, self.leg_yaw_rad, self.leg_lift_rad],
                        axis=-1).reshape(*self.leg_yaw_rad.shape[:-1], -1)

    def stance(self):
        """Ideal stance of the 2N legs, L1..LN then R1..RN, (..., 2N)."""
        import numpy as np
        return np.concatenate([self.stance_l, self.stance_r], axis=-1)


def _leg_angle_np(phase_rad, duty: float, amplitude_rad: float):
    """`leg_angle` on arrays of contact phase in [0, 2 pi)."""
    import numpy as np
    return np.where(phase_rad < TWO_PI * duty, amplitude_rad * np.cos(phase_rad / (2.0 * duty)),
                    -amplitude_rad * np.cos((phase_rad - TWO_PI * duty) / (2.0 * (1.0 - duty))))


@dataclass
class AmplitudeBlend:
    """Brings a new A_v in without a position jump.

    A critically damped second-order filter (A_v and its rate both continuous) with
    natural frequency equal to the body-phase rate omega. The pitch target is
    A(t) cos(2 omega t + c); its rate is A' cos - 2 omega A sin, whose magnitude is at
    most sqrt(A'^2 + (2 omega A)^2). With the filter's rate bounded well below
    2 omega |A_target - A|, a change of A_v never moves a pitch joint faster than the
    gait itself moves it at the larger of the two amplitudes. It settles (to 1 %) in
    about 1.1 periods.
    """

    omega_rad_s: float
    value_rad: float = 0.0
    rate_rad_s: float = 0.0
    target_rad: float = 0.0

    def set_target(self, a_v_rad: float) -> None:
        self.target_rad = a_v_rad

    def step(self, dt_s: float) -> float:
        w = self.omega_rad_s
        # exact-enough semi-implicit integration; dt << 1/omega at any useful loop rate
        acc = w * w * (self.target_rad - self.value_rad) - 2.0 * w * self.rate_rad_s
        self.rate_rad_s += acc * dt_s
        self.value_rad += self.rate_rad_s * dt_s
        return self.value_rad
