"""Model 1 of the paper and the slip analysis behind it, vectorised, for a board.

Model 1 gives the band of speed v / v_open consistent with a contact ratio gamma,
from the distribution of the toes' slip angles; the default distribution comes
from the gait's flat-ground kinematics, or from a file of measured angles.
Equations: `firmware/CONVENTIONS.md` ("Model 1"); readings [R7]..[R11] (Model 2's
[R1]..[R6] are in `polypod.firmware.contact_model`).

Model 1
[R7] beta is the angle between the robot's forward direction and the friction on
     the toe (the reverse of the toe's slip velocity over the ground), so
     cos beta > 0 is thrust. The paper's phi "between the direction of motion of a
     tip and the forward direction" needs this reading for F_m = mu F_w cos(phi) to
     be thrust when the leg retracts.
[R8] F'/(mu F_w) = sum_i Pr_i [w_i cos beta_i - (1 - w_i)] (drag inside the sum).
     For a gamma its band is exact: F' = sum Pr_i w_i (1 + cos beta_i) - 1 is linear
     in w, so with sum Pr_i w_i = gamma it is a fractional knapsack, solved by
     filling w in order of cos beta (descending for the top edge, ascending for the
     bottom).
[R9] v / v_open = 1 + k F'/(mu F_w), k = mu F_w / (C v_open), and the printed
     C = int_0^pi mu F_w / v_open sin(atan(v_open / v_x(tau))) dtau gives
     k = 1 / int_stance sin(atan(v_open / |v_x|)) dtau, tau the contact phase over
     the stance (0..pi at D = 0.5), taken as printed (no normalisation), averaged over
     the legs. A speed is never negative: the band is clipped at 0.
[R10] The flat-ground kinematics behind v_x and the default slip distribution: a
     chain of modules bent by the gait's lateral wave (joint i at the front of module
     i, positive yaw turns module i counter-clockwise from module i-1); toe = leg
     pivot + r (cos theta_leg sideways + sin theta_leg forward). The body frame is the
     modules' centroid and mean heading; in the ideal steady state it moves straight
     ahead at v_open, its heading fixed. v_open is the speed at which the mean of
     cos beta over all stance samples is 0 (forward force balance with the weight
     spread evenly over the stance feet); lateral and torque balance are neglected.
     v_x is the toe's speed across the heading.
[R11] A binned slip distribution represents each bin by the angle whose cosine is the
     mean cosine of the samples in it, so binning keeps the sample mean thrust
     sum Pr cos beta exactly (Model 1 uses beta only through cos beta).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from polypod.firmware.contact_model import TWO_PI
from polypod.firmware.gait import Gait

PAPER_FIT_SLOPE = 1.065        # v / v_open ~= 1.065 (F'/(mu F_w) + 1), printed fit


# ---------------------------------------------------------------- Model 1
def _distribution(beta_rad, pr) -> tuple[np.ndarray, np.ndarray]:
    beta = np.atleast_1d(np.asarray(beta_rad, dtype=float))
    p = np.atleast_1d(np.asarray(pr, dtype=float))
    if beta.shape != p.shape or beta.ndim != 1:
        raise ValueError("beta and Pr must be 1-D arrays of the same length")
    if np.any(p < 0) or not np.all(np.isfinite(p)) or p.sum() <= 0:
        raise ValueError("Pr must be finite, >= 0 and not all 0")
    keep = p > 0
    return beta[keep], p[keep] / p.sum()


def friction_band(beta_rad, pr, gamma) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of F'/(mu F_w) over all w in [0, 1] with sum Pr w = gamma [R8].

    F' + 1 = sum Pr_i w_i (1 + cos beta_i): the best fills the bins of largest cos
    beta first, the worst the smallest; each edge is the piecewise-linear running
    sum of the sorted bins, evaluated at gamma (np.interp is exact there).
    """
    beta, p = _distribution(beta_rad, pr)
    g = np.asarray(gamma, dtype=float)
    if np.any((g < 0) | (g > 1)) or not np.all(np.isfinite(g)):
        raise ValueError("gamma must lie in [0, 1]")
    value = 1.0 + np.cos(beta)                       # F' gained per unit of contact weight
    edges = []
    for order in (np.argsort(value, kind="stable"), np.argsort(-value, kind="stable")):
        cw = np.concatenate([[0.0], np.cumsum(p[order])])
        cv = np.concatenate([[0.0], np.cumsum(p[order] * value[order])])
        edges.append(np.interp(g, cw, cv) - 1.0)
    return edges[0], edges[1]


def speed_from_friction(f_norm, k: float) -> np.ndarray:
    """v / v_open = 1 + k F'/(mu F_w), never negative [R9]."""
    if not k > 0:
        raise ValueError("k must be > 0")
    return np.maximum(0.0, 1.0 + k * np.asarray(f_norm, dtype=float))


def paper_fit(f_norm) -> np.ndarray:
    """The paper's printed fit v / v_open ~= 1.065 (F'/(mu F_w) + 1)."""
    return PAPER_FIT_SLOPE * (np.asarray(f_norm, dtype=float) + 1.0)


@dataclass(frozen=True)
class SpeedBand:
    gamma: np.ndarray
    friction_low: np.ndarray   # F'/(mu F_w)
    friction_high: np.ndarray
    speed_low: np.ndarray      # v / v_open, derived form
    speed_high: np.ndarray
    fit_low: np.ndarray        # v / v_open, the paper's printed fit
    fit_high: np.ndarray


def speed_band(beta_rad, pr, gamma, k: float) -> SpeedBand:
    """Model 1: the exact band of v / v_open consistent with gamma, and the paper's fit."""
    lo, hi = friction_band(beta_rad, pr, gamma)
    return SpeedBand(np.asarray(gamma, dtype=float), lo, hi, speed_from_friction(lo, k),
                     speed_from_friction(hi, k), paper_fit(lo), paper_fit(hi))


def k_from_lateral_speed(v_open_m_s: float, v_x_m_s, stance_rad: float = math.pi) -> float:
    """k = mu F_w / (C v_open) = 1 / int_stance sin(atan(v_open / |v_x|)) dtau [R9].

    `v_x_m_s`: the toe's lateral speed at equal steps of the stance (midpoints), one
    row per leg if 2-D (the legs are averaged); `stance_rad` the stance's length in
    contact phase (pi at D = 0.5).
    """
    vx = np.abs(np.asarray(v_x_m_s, dtype=float))
    if not v_open_m_s > 0:
        raise ValueError("v_open must be > 0")
    s = v_open_m_s / np.hypot(v_open_m_s, vx)       # sin(atan(a / b)) = a / sqrt(a^2 + b^2)
    return 1.0 / (stance_rad * float(np.mean(s)))


# ------------------------------------------------- flat-ground kinematics [R10]
@dataclass(frozen=True)
class FlatGround:
    toe_body_m: np.ndarray     # (T + 1, 2N, 2) toe (x right, y forward) in the body frame, one cycle incl. its end
    stance: np.ndarray         # (T + 1, 2N) ideal stance
    dt_s: float
    v_open_m_s: float          # steady-state speed: mean cos beta over stance = 0
    step_v_m_s: np.ndarray     # (T, 2N, 2) toe velocity over the ground, sample k to k + 1, at v_open
    step_stance: np.ndarray    # (T, 2N) both ends in stance

    def world_m(self, v_m_s: float | None = None) -> np.ndarray:
        v = self.v_open_m_s if v_m_s is None else v_m_s
        t = np.arange(self.toe_body_m.shape[0]) * self.dt_s
        return self.toe_body_m + np.stack([np.zeros_like(t), v * t], axis=1)[:, None, :]


def flat_ground(board, samples_per_cycle: int = 720) -> FlatGround:
    """Ideal toe trajectories on flat ground in the steady state [R10]."""
    g, geo = Gait(board), board.geometry
    period = g.period_s
    law = g.grid(period * np.arange(samples_per_cycle + 1)[:, None] / samples_per_cycle)   # (T+1, N)
    yaw_joint = law.body_yaw_rad
    # joint 1 turns module 1 against the head only: a common rotation the mean heading removes
    psi = np.cumsum(yaw_joint, axis=1)
    fwd = np.stack([-np.sin(psi), np.cos(psi)], axis=-1)        # module forward (x right, y forward)
    left = np.stack([-np.cos(psi), -np.sin(psi)], axis=-1)
    s = geo.segment_length_m
    joint = np.concatenate([np.zeros((len(psi), 1, 2)), -s * np.cumsum(fwd, axis=1)[:, :-1]], axis=1)
    centre = joint - 0.5 * s * fwd
    pivot = joint - geo.d_l_m * fwd
    th_l = law.leg_yaw_rad[..., None]
    th_r = law.right_leg_rad[..., None]                          # positive toward the head
    reach, lat = geo.h_l1_m + geo.h_l2_m, geo.leg_pivot_lateral_m
    toe_l = pivot + lat * left + reach * (np.cos(th_l) * left + np.sin(th_l) * fwd)
    toe_r = pivot - lat * left + reach * (-np.cos(th_r) * left + np.sin(th_r) * fwd)
    toe = np.concatenate([toe_l, toe_r], axis=1)                # (T+1, 2N, 2), L1..LN R1..RN
    # body frame: origin at the modules' centroid, y along their mean heading
    mean_psi = psi.mean(axis=1)[:, None, None]
    rel_xy = toe - centre.mean(axis=1, keepdims=True)
    c, sn = np.cos(-mean_psi[..., 0]), np.sin(-mean_psi[..., 0])
    x = c * rel_xy[..., 0] - sn * rel_xy[..., 1]
    y = sn * rel_xy[..., 0] + c * rel_xy[..., 1]
    toe_body = np.stack([x, y], axis=-1)
    stance = law.stance()
    dt = period / samples_per_cycle
    step = np.diff(toe_body, axis=0) / dt                        # body-frame toe velocity
    step_stance = stance[:-1] & stance[1:]
    v_open = _balance_speed(step[step_stance])
    step_v = step + np.array([0.0, v_open])
    return FlatGround(toe_body, stance, dt, v_open, step_v, step_stance)


def _balance_speed(v_body: np.ndarray, iterations: int = 80) -> float:
    """v at which the mean over stance samples of cos beta is 0 (it falls with v)."""
    def mean_cos(v):
        vy = v_body[:, 1] + v
        return float(np.mean(-vy / np.hypot(v_body[:, 0], vy)))
    lo, hi = 0.0, 1.0
    while mean_cos(hi) > 0:
        hi *= 2.0
    if mean_cos(lo) <= 0:
        return 0.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mean_cos(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def k_from_geometry(board, v_open_m_s: float | None = None, samples_per_cycle: int = 720) -> float:
    """k from the toe's lateral speed on flat ground [R9, R10]; v_open defaults to the
    kinematic steady-state speed (pass the measured one from a flat-ground run)."""
    fg = flat_ground(board, samples_per_cycle)
    v = fg.v_open_m_s if v_open_m_s is None else v_open_m_s
    duty = board.gait.duty_factor
    rows = [fg.step_v_m_s[fg.step_stance[:, j], j, 0] for j in range(fg.step_stance.shape[1])]
    # one mean per leg, then over legs (the stance has the same length on every leg)
    per_leg = [1.0 / k_from_lateral_speed(v, r, TWO_PI * duty) for r in rows if len(r)]
    return 1.0 / float(np.mean(per_leg))


# ------------------------------------------------- slip-angle distributions
def slip_angles_from_trajectories(toe_xy_m, heading_rad, stance=None, min_step_m: float = 1e-9) -> np.ndarray:
    """Slip angles beta (rad) of measured toe trajectories [R7].

    toe_xy_m: (T, 2) or (T, L, 2) world positions (x, y) of toes at T samples;
    heading_rad: (T,) or scalar, the robot's forward direction, counter-clockwise
    from the world x axis; stance: optional (T,) or (T, L) bool, True while the toe
    is (ideally) in stance. A step from sample t to t + 1 counts when both ends are in
    stance and the toe moved at least `min_step_m`; beta is the angle from the
    heading (mean of its two ends) to the friction on the toe (minus the step),
    positive counter-clockwise, in (-pi, pi].
    """
    p = np.asarray(toe_xy_m, dtype=float)
    if p.ndim == 2:
        p = p[:, None, :]
    if p.ndim != 3 or p.shape[2] != 2 or p.shape[0] < 2:
        raise ValueError("toe positions must be (T, 2) or (T, L, 2) with T >= 2")
    h = np.broadcast_to(np.asarray(heading_rad, dtype=float), (p.shape[0],))
    h_mid = h[:-1] + 0.5 * np.angle(np.exp(1j * (h[1:] - h[:-1])))
    d = -(p[1:] - p[:-1])                                        # friction opposes the slip
    ok = np.hypot(d[..., 0], d[..., 1]) >= min_step_m
    if stance is not None:
        st = np.asarray(stance, dtype=bool)
        st = st[:, None] if st.ndim == 1 else st
        ok &= st[:-1] & st[1:]
    fx, fy = np.cos(h_mid)[:, None], np.sin(h_mid)[:, None]
    along = fx * d[..., 0] + fy * d[..., 1]
    across = fx * d[..., 1] - fy * d[..., 0]
    return np.arctan2(across, along)[ok]


def slip_distribution(angles_rad, bins: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """(beta_i, Pr_i) from slip-angle samples: `bins` equal bins over (-pi, pi];
    each bin's angle has the mean cosine of its samples [R11] (empty bins: the centre,
    Pr 0)."""
    a = np.asarray(angles_rad, dtype=float).ravel()
    if a.size == 0 or not np.all(np.isfinite(a)):
        raise ValueError("no finite slip angles")
    if bins < 1:
        raise ValueError("bins must be >= 1")
    a = np.angle(np.exp(1j * a))
    edges = np.linspace(-math.pi, math.pi, bins + 1)
    idx = np.clip(np.searchsorted(edges, a, side="left") - 1, 0, bins - 1)
    count = np.bincount(idx, minlength=bins).astype(float)
    cos_sum = np.bincount(idx, weights=np.cos(a), minlength=bins)
    centre = 0.5 * (edges[:-1] + edges[1:])
    mean_cos = np.where(count > 0, cos_sum / np.maximum(count, 1.0), np.cos(centre))
    beta = np.sign(centre) * np.arccos(np.clip(mean_cos, -1.0, 1.0))
    beta = np.where(centre == 0.0, np.arccos(np.clip(mean_cos, -1.0, 1.0)), beta)
    return beta, count / count.sum()


def flat_ground_slip(board, bins: int = 36, samples_per_cycle: int = 720) -> tuple[np.ndarray, np.ndarray, float]:
    """Default slip distribution from the gait geometry: every stance step of every
    toe over one ideal flat-ground cycle [R10]; returns (beta, Pr, v_open_m_s)."""
    fg = flat_ground(board, samples_per_cycle)
    world = fg.world_m()
    angles = slip_angles_from_trajectories(world, math.pi / 2, fg.stance)
    beta, pr = slip_distribution(angles, bins)
    return beta, pr, fg.v_open_m_s


def load_slip_angles_deg(path) -> np.ndarray:
    """Slip angles from a text file, returned in radians.

    Format: one angle in degrees per line (beta as in [R7]: 0 = the friction on the
    toe points straight ahead; the sign does not matter to Model 1). Blank lines and
    lines starting with `#` are skipped; an optional trailing comma is allowed.
    """
    out = []
    for no, line in enumerate(Path(path).read_text().splitlines(), 1):
        s = line.strip().rstrip(",").strip()
        if not s or s.startswith("#"):
            continue
        try:
            v = float(s)
        except ValueError:
            raise ValueError(f"{path}:{no}: {line.strip()!r} is not an angle in degrees (one per line)") from None
        if not math.isfinite(v):
            raise ValueError(f"{path}:{no}: {line.strip()!r} is not a finite angle")
        out.append(v)
    if not out:
        raise ValueError(f"{path}: no slip angles (one angle in degrees per line)")
    return np.radians(np.asarray(out))
