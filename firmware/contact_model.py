"""Model 2 of the paper, vectorised, with the geometry of a board: the contact ratio
gamma from terrain rugosity R_g and the vertical amplitude A_v.

The `model` controller runs on it, so it lives with the firmware; Model 1 (speed
from gamma) and the slip analysis are the lab's (`polypod.lab.speed_model`).
Equations: `CONVENTIONS.md` beside this file ("Model 2"). Where the paper is
ambiguous polypod takes the readings below; the code cites them as [Rn].

Model 2
[R1] Delta H ~ N(0, sigma), sigma = 15 R_g cm. S = 1 is a step down (Delta H <= 0,
     probability p_1 = 0.5), S = 2 a step up. The probabilities are conditional on S:
     given S = 1 the drop depth |Delta H| is half-normal, so
     Pr(|Delta H| > x | S = 1) = erfc(x / (sigma sqrt 2)) for x >= 0 and 1 for x < 0;
     the same for Pr(Delta H > x | S = 2). (Read literally, Pr(Delta H > h_r | S = 1)
     with Delta H <= 0 would be 0: CONVENTIONS.md reads Delta H there as the depth of the drop.)
[R2] theta_v(t) of a leg is the pitch of the body joint at the front of its module
     (it lowers that module's leg pivot by d_l sin theta_v), over the leg's own ideal
     stance, from the gait including vertical_phase. Positive theta_v counts as
     lowering: it deepens the reach h_r = d_l sin + h_l cos and adds h = d_l sin
     theta_v to a step up; negative theta_v lifts, relieving a step up.
[R3] D_s(t) is how far the leg pivot has moved forward over the pinned toe since
     touch-down, along the module: r (sin Theta_leg - sin theta_leg(t)), with
     r = h_l1 + h_l2 the leg's reach taken straight and level (the board gives no
     pivot height). Only the fore-aft part counts: the knee hinge bends fore-aft.
[R4] "Mean over stance steps" is the mean over m samples at the midpoints of m equal
     steps of each leg's stance phase, pooled over all legs (the sensed gamma pools
     the same way). Touch-down itself (D_s = 0, nothing restored yet) is a single
     instant; midpoints keep gamma continuous as R_g -> 0.
[R5] Flat ground (R_g = 0) is the limit sigma -> 0+ with p_1 kept at 0.5: a sample
     loses contact when its threshold is <= 0, i.e. the foot cannot reach the
     stance plane (h_r <= 0) or the wave presses it down further than retraction
     has recovered (h >= dh'). gamma' (flat-ground gamma) is gamma at R_g = 0 at the
     same A_v.
[R6] P_e = 1 - gamma / gamma' (the share of flat-ground contacts that the terrain
     flips, zero on flat ground). The paper prints P_e = (1 - gamma) / gamma', which
     is non-zero on flat ground when A_v > 0; it is returned as `p_e_printed` for
     comparison only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from polypod.firmware.gait import Gait

TWO_PI = 2.0 * math.pi
SIGMA_M_PER_RG = 0.15          # sigma = 15 R_g cm (paper)
P_1 = 0.5                      # Pr(Delta H <= 0) for a zero-mean normal (paper)
R_G_MAX = 1.0                  # inversion bracket: sigma = 15 cm, far beyond the lab's 0.32


# ---------------------------------------------------------------- shared
def erfc(x):
    """Complementary error function on arrays (numpy has none; scipy is not a
    dependency): Numerical Recipes' Chebyshev fit, relative error < 1.2e-7 for all x."""
    x = np.asarray(x, dtype=float)
    z = np.abs(x)
    t = 1.0 / (1.0 + 0.5 * z)
    poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 + t * (
        -0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (
            -0.82215223 + t * 0.17087277))))))))
    r = t * np.exp(-z * z + poly)
    return np.where(x >= 0.0, r, 2.0 - r)


def stance_phases_rad(duty: float, samples: int) -> np.ndarray:
    """Contact phase at the midpoints of `samples` equal steps of the stance [R4]."""
    return TWO_PI * duty * (np.arange(samples) + 0.5) / samples


def _tail(x, sigma_m):
    """Pr(|Delta H| > x) given the sign of Delta H [R1]; at sigma = 0 the limit [R5]."""
    x = np.maximum(x, 0.0)
    rough = sigma_m > 0.0
    z = np.where(rough, x / np.where(rough, sigma_m, 1.0), np.where(x > 0.0, 60.0, 0.0))
    # a threshold <= 0 is lost for certain: exactly 1, not the fit's erfc(0) = 1 + 3e-8
    return np.where(z > 0.0, np.minimum(erfc(np.minimum(z, 60.0) / math.sqrt(2.0)), 1.0), 1.0)


# ---------------------------------------------------------------- Model 2
@dataclass(frozen=True)
class Contact:
    """Model 2's prediction; every field broadcasts over the R_g and A_v given."""
    gamma: np.ndarray
    p_loss: np.ndarray
    p_loss_1: np.ndarray       # step down: foot cannot reach
    p_loss_2: np.ndarray       # step up: leg deformed
    gamma_flat: np.ndarray     # gamma' = gamma at R_g = 0, same A_v
    p_e: np.ndarray            # 1 - gamma / gamma' [R6]
    p_e_printed: np.ndarray    # (1 - gamma) / gamma', the paper's printed form


class ContactModel:
    """Model 2 for one board: the stance profile is computed once, then any R_g x A_v."""

    def __init__(self, board, samples: int = 64, p_1: float = P_1):
        if samples < 1:
            raise ValueError("samples must be >= 1")
        geo, g = board.geometry, Gait(board)
        self.p_1 = p_1
        self.d_l, self.h_l = geo.d_l_m, geo.h_l_m
        phi = stance_phases_rad(g.duty_factor, samples)                       # each leg's own phase
        # the gait's law at the times each leg is at phi: tau_b - lag_k = phi + coord for a
        # left leg, phi - pi + coord for a right one (its phase runs pi ahead) [R2]
        lags = np.asarray(g.lags_rad)[None, :]
        left = g.grid((phi[:, None] + g.coordination_rad + lags) / g.omega_rad_s, 1.0)
        right = g.grid((phi[:, None] - math.pi + g.coordination_rad + lags) / g.omega_rad_s, 1.0)
        unit_pitch = np.concatenate([left.body_pitch_rad.T, right.body_pitch_rad.T])     # theta_v / A_v, (2N, S)
        theta_leg = np.concatenate([left.leg_yaw_rad.T, right.right_leg_rad.T])          # in stance, (2N, S)
        reach = geo.h_l1_m + geo.h_l2_m
        d_s = reach * (math.sin(g.leg_amplitude_rad) - np.sin(theta_leg))          # [R3]
        ratio = np.minimum(d_s / geo.h_l2_m, 1.0)
        dh = geo.h_l2_m * (1.0 - np.sqrt(1.0 - ratio * ratio))          # cos(asin(x)) = sqrt(1 - x^2)
        # Every leg sees the same profile (the doubled wave cancels the lags), but pool
        # through unique so the mean stays exact for any gait: grid cost / 2N.
        pairs = np.round(np.stack([unit_pitch.ravel(), dh.ravel()], axis=1), 12)
        uniq, counts = np.unique(pairs, axis=0, return_counts=True)
        self.unit_pitch, self.dh_m = uniq[:, 0], uniq[:, 1]
        self.weight = counts / counts.sum()
        self.samples = samples

    def predict(self, r_g, a_v_rad) -> Contact:
        """Model 2 at R_g and A_v (arrays broadcast against each other)."""
        r_g = np.asarray(r_g, dtype=float)
        a_v = np.asarray(a_v_rad, dtype=float)
        if np.any(r_g < 0) or not np.all(np.isfinite(r_g)):
            raise ValueError("R_g must be finite and >= 0")
        theta = a_v[..., None] * self.unit_pitch                       # (..., U): depends on A_v only
        sin_t, cos_t = np.sin(theta), np.cos(theta)
        h_r = self.d_l * sin_t + self.h_l * cos_t                      # reach below the stance plane
        up = self.dh_m - self.d_l * sin_t                              # dh'(t) - h(t)
        sigma = (SIGMA_M_PER_RG * r_g)[..., None]
        w = self.weight
        p1 = _tail(h_r, sigma) @ w
        p2 = _tail(up, sigma) @ w
        p_loss = self.p_1 * p1 + (1.0 - self.p_1) * p2
        gamma = 1.0 - p_loss
        flat = 1.0 - (self.p_1 * (h_r <= 0.0) @ w + (1.0 - self.p_1) * (up <= 0.0) @ w)
        flat = np.broadcast_to(flat, gamma.shape)
        safe = np.where(flat > 0.0, flat, 1.0)
        p_e = np.where(flat > 0.0, 1.0 - gamma / safe, np.nan)
        p_e_printed = np.where(flat > 0.0, (1.0 - gamma) / safe, np.nan)
        return Contact(gamma, p_loss, p1, p2, flat, p_e, p_e_printed)

    def gamma(self, r_g, a_v_rad) -> np.ndarray:
        return self.predict(r_g, a_v_rad).gamma

    def grid(self, r_g, a_v_rad) -> Contact:
        """Every R_g (rows) x every A_v (columns)."""
        return self.predict(np.asarray(r_g, dtype=float)[:, None], np.asarray(a_v_rad, dtype=float)[None, :])

    def invert(self, gamma, a_v_rad, r_g_max: float = R_G_MAX, tol: float = 1e-9) -> np.ndarray:
        """The R_g at which Model 2 predicts `gamma` at `a_v_rad` (arrays broadcast).

        gamma never rises with R_g (each tail grows with sigma), so bisection on
        [0, r_g_max]; a gamma above the flat value gives 0, below gamma(r_g_max) gives
        r_g_max. Where gamma is flat in R_g any R_g of the plateau is an answer.
        """
        target = np.asarray(gamma, dtype=float)
        a_v = np.asarray(a_v_rad, dtype=float)
        shape = np.broadcast_shapes(target.shape, a_v.shape)
        lo, hi = np.zeros(shape), np.full(shape, float(r_g_max))
        for _ in range(max(1, math.ceil(math.log2(r_g_max / tol)))):
            mid = 0.5 * (lo + hi)
            above = self.gamma(mid, a_v) > target
            lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
        return 0.5 * (lo + hi)

    def best_a_v(self, r_g, a_v_candidates_rad) -> tuple[np.ndarray, np.ndarray]:
        """(A_v, gamma) maximising predicted gamma at each R_g over the candidates
        (the smallest A_v among equals)."""
        cand = np.asarray(a_v_candidates_rad, dtype=float)
        r = np.atleast_1d(np.asarray(r_g, dtype=float))
        g = self.grid(r, cand).gamma
        k = np.argmax(g, axis=1)
        a, best = cand[k], g[np.arange(len(r)), k]
        if np.ndim(r_g) == 0:
            return a[0], best[0]
        return a, best
