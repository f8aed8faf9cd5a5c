"""The kinematic simulator: a HAL over servos, a planar module chain, a vertical model of
each module over the terrain and a quasi-static friction balance for progress.

The default backend of `polypod run`, the tests' simulator and the fast one for sweeps.
Time advances only while the firmware sleeps (`VirtualClock` calls `_advance`). The
model, its equations and what it cannot show: docs/simulators.md, "Kinematic (`sim_hal/kinematic.py`, the default)".
Every constant is the board's or a field of `KinematicParams`, with its source or
marked ASSUMPTION.
"""
from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from polypod.boards.servos import MODELS
from polypod.hal.interfaces import ContactReading, Hal, HalFault, contact_states
from polypod.sim.balance import balance_velocity
from polypod.sim.chain import pivot_offsets_m
from polypod.sim.clock import VirtualClock
from polypod.sim.counts import counts_model
from polypod.sim.terrain import Terrain, make_terrain


# Constants identified from the physics simulator on flat ground (`polypod surrogate
# identify --write`, polypod.lab.surrogate): data beside this file, not code.
IDENTIFIED_PATH = Path(__file__).with_name("kinematic_identified.toml")
IDENTIFIED_KEYS = ("knee_hold_fraction", "chain_sag_ratio", "toe_deflection_m", "fold_force_fraction",
                   "belly_deflection_m")


def load_identified(path: Path = IDENTIFIED_PATH) -> dict[str, float]:
    """{name: value} from the identified-constants file; a bad file is a one-line ValueError."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"{path}: cannot read the identified constants ({e}); "
                         f"regenerate it with `polypod surrogate identify --write`") from None
    out = {}
    for key in IDENTIFIED_KEYS:
        entry = data.get(key)
        value = entry.get("value") if isinstance(entry, dict) else None
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
            raise ValueError(f"{path}: {key} needs {{ value = <number > 0>, source = \"...\" }}; "
                             f"regenerate it with `polypod surrogate identify --write`")
        out[key] = float(value)
    return out


@functools.cache
def _shipped_identified() -> dict[str, float]:
    """The shipped file, read once, when the first `KinematicParams` takes a default from it."""
    return load_identified()


def _identified(key: str):
    """A field whose default is the identified value of `key` (read when first needed)."""
    return field(default_factory=lambda: _shipped_identified()[key])


@dataclass(frozen=True)
class KinematicParams:
    """The simulator's own physical constants (geometry and masses are the board's)."""

    # Friction. Only the ratio mu_belly / mu_toe changes the quasi-static balance.
    mu_toe: float = 0.5             # ASSUMPTION: printed toe on wooden blocks (PLA on wood 0.3-0.6)
    mu_belly: float = 0.3           # ASSUMPTION: PLA belly plate sliding on wood
    # Servos move at their model's no-load speed, the catalogue's (docs/hardware.md, "Servo models")
    cable_ratio: float = 1.0        # leg pitch per lift-servo angle (board: 1:1 cable drum)
    quantise_reads: bool = True     # present angles in whole servo units, as the bus reports them
    # Legs and body, vertically. IDENTIFIED: defaults from kinematic_identified.toml, fitted to
    # the physics simulator on flat ground, read when first needed; how and why:
    # docs/simulators.md, "The kinematic simulator as the physics simulator's surrogate".
    # the most a straight leg carries before its knee folds, / module weight (1: the paper's
    # step-up model, a toe that must lift its module folds; math.inf: rigid legs)
    knee_hold_fraction: float = _identified("knee_hold_fraction")
    fold_force_fraction: float = _identified("fold_force_fraction")  # knee band force of a folded leg / module weight
    toe_deflection_m: float = _identified("toe_deflection_m")        # toe travel + leg flex under one module's weight
    belly_deflection_m: float = _identified("belly_deflection_m")    # belly plate under one module's weight
    # sag at which the chain carries all of a module's weight, / the board's h_l: how far the
    # rest of the body lets a module down (the physics simulator's whole chain lowers)
    chain_sag_ratio: float = _identified("chain_sag_ratio")
    support_neighbours: int = 1     # ASSUMPTION: modules each side whose footholds set the carried plane
    # Toe sensor: None = the board's toe sensor's own figure (boards/sensors.py; MPR121: the
    # paper's suspended > 200, grounded < 5, contact below 50), a number overrides it
    suspended_counts: float | None = None
    grounded_counts: float | None = None
    count_noise: float | None = None
    toe_full_load_fraction: float = 0.5  # ASSUMPTION: load that presses the toe fully home / module weight
    # Numerics
    slip_regularisation_m_s: float = 1e-3  # eps of the smoothed Coulomb law; << toe speeds (~2 cm/s)
    max_step_s: float = 0.01        # longest integration step (the board's 100 Hz tick)
    gravity_m_s2: float = 9.81

    def rigid_legs(self) -> "KinematicParams":
        """The rigid-leg variant (paper appendix, "Compliant leg test"): knees never fold."""
        return replace(self, knee_hold_fraction=math.inf)


@dataclass(frozen=True)
class Truth:
    """What the sensors cannot tell: the simulator's ground truth at the present time."""

    t_s: float
    pose: tuple[float, float, float]          # head frame: x, y (m), heading (rad)
    toe_m: tuple[tuple[float, float, float], ...]  # per leg (L1..LN, R1..RN): x, y, z of the toe
    toe_load_n: tuple[float, ...]
    toe_touching: tuple[bool, ...]            # the toe is on the ground (any load)
    toe_folded: tuple[bool, ...]              # ... with its knee folded (leaning on its band)
    belly_load_n: tuple[float, ...]           # per module
    sag_m: tuple[float, ...]                  # per module, below its carried plane (negative: lifted)


class _Joints:
    def __init__(self, sim: "KinematicSim"):
        self._sim = sim

    def read(self) -> list[float]:
        s = self._sim
        if not s.params.quantise_reads:
            return list(s.present)
        return [round(a * per_unit) * unit for a, per_unit, unit
                in zip(s.present, s._units_per_rad, s._resolution_rad)]

    def write(self, goals_rad) -> None:
        s = self._sim
        if len(goals_rad) != len(s.goals):
            raise ValueError(f"kinematic sim: {len(goals_rad)} goals for {len(s.goals)} joints (board joint order)")
        s.goals = [lo if g < lo else (hi if g > hi else g) for g, lo, hi in zip(goals_rad, s._min_rad, s._max_rad)]


class _Contacts:
    def __init__(self, sim: "KinematicSim"):
        self._sim = sim

    def read(self) -> ContactReading:
        s = self._sim
        counts = s._sensor.read_all(s.toe_load, s._full_load_n)
        return ContactReading(contact_states(counts, s._thresholds, s._contact_below), counts)


class KinematicSim(Hal):
    """The HAL over the kinematic world. `terrain` is a spec (`make_terrain`, seeded with
    `seed`) or a Terrain; `seed` also seeds the sensor noise. Ground truth for tests and
    experiments: `truth()`, `odometry_m()`; the state lists (`present`, `goals`,
    `toe_load`, ...) are the simulator's own, not to be written from outside.

    Points are indexed toes first (L1..LN, R1..RN: leg k is module k mod N), then one
    belly point per module (under its leg pivot)."""

    def __init__(self, board, terrain: "str | Terrain" = "flat", seed: int = 0, realtime: bool = False,
                 params: KinematicParams | None = None):
        self.params = p = params or KinematicParams()
        super().__init__(board=board, clock=VirtualClock(self._advance, realtime=realtime),
                         joints=_Joints(self), contacts=_Contacts(self), is_simulated=True)
        self.terrain = make_terrain(terrain, seed) if isinstance(terrain, str) else terrain
        self.seed = int(seed)
        n = self.n = board.modules
        geo = board.geometry
        self._segment_m, self._pivot_lateral_m = geo.segment_length_m, geo.leg_pivot_lateral_m
        self._h_l1_m, self._h_l2_m, self._d_l_m, self._h_l_m = geo.h_l1_m, geo.h_l2_m, geo.d_l_m, geo.h_l_m
        self._belly_clearance_m, self._leg_pitch_max_rad = geo.belly_clearance_m, geo.leg_pitch_max_rad
        weight_n = self._weight_n = (geo.module_mass_kg + 2.0 * geo.leg_mass_kg) * p.gravity_m_s2   # one module's
        # the springs a module settles on: the chain holds all of its weight at a sag of
        # chain_sag_ratio x h_l, a toe and the belly at their deflections
        self._chain_stiffness_n_m = weight_n / max(p.chain_sag_ratio * self._h_l_m, 1e-4)
        self._toe_stiffness_n_m = weight_n / p.toe_deflection_m
        self._belly_stiffness_n_m = weight_n / p.belly_deflection_m
        self._fold_force_n = p.fold_force_fraction * weight_n
        self._knee_hold_n = p.knee_hold_fraction * weight_n
        self._full_load_n = p.toe_full_load_fraction * weight_n
        self._slip_eps2_m2_s2 = p.slip_regularisation_m_s ** 2

        joints = board.joints
        self._speed_rad_s = [math.radians(MODELS[j.model].speed_deg_s) for j in joints]
        self._min_rad = [j.min_rad for j in joints]
        self._max_rad = [j.max_rad for j in joints]
        self._resolution_rad = [math.radians(MODELS[j.model].resolution_deg) for j in joints]
        self._units_per_rad = [1.0 / r for r in self._resolution_rad]
        self.present = [0.0] * (4 * n)
        self.goals = [0.0] * (4 * n)
        self.torque = False
        self._thresholds = [leg.threshold_counts for leg in board.legs]
        self._sensor = counts_model(board, seed, p.suspended_counts, p.grounded_counts, p.count_noise)
        self._contact_below = board.sensors.model.contact_below

        # world pose of the head frame; its last body velocity (Newton warm start)
        self.x_m, self.y_m, self.heading_rad = 0.0, 0.0, 0.0
        self._v = [0.0, 0.0, 0.0]
        self._v_prev = [0.0, 0.0, 0.0]
        self.t_s = 0.0
        # per leg (L1..LN, R1..RN) and per module state
        self.toe_load = [0.0] * (2 * n)
        self.toe_touching = [False] * (2 * n)
        self.toe_folded = [False] * (2 * n)
        self._touchdown_fwd_m = [0.0] * (2 * n)   # toe's forward offset in its module when it touched down
        self.belly_load = [0.0] * n
        self.sag = [0.0] * n
        self._toe_z_m = [0.0] * (2 * n)
        self._ground_m = [0.0] * (3 * n)           # under every point
        self._cached_block = [None] * (3 * n)      # terrain block of each point, to skip repeated look-ups
        self._cached_height_m = [0.0] * (3 * n)
        self._points = self._chain()                # head-frame points
        self._ground_under_points()
        self._vertical()

    # ------------------------------------------------------------------ HAL
    def activate(self) -> None:
        self.torque = True

    def deactivate(self) -> None:
        self.torque = False

    def odometry_m(self) -> tuple[float, float]:
        """Body centre (mean of the module centres) in the terrain frame."""
        n, segment_m = self.n, self._segment_m
        centre_x_m = centre_y_m = 0.0
        joint_x_m = joint_y_m = module_heading_rad = 0.0
        present = self.present
        for i in range(n):
            if i:
                module_heading_rad += present[4 * i]
            ux, uy = math.cos(module_heading_rad), math.sin(module_heading_rad)
            centre_x_m += joint_x_m - 0.5 * segment_m * ux
            centre_y_m += joint_y_m - 0.5 * segment_m * uy
            joint_x_m -= segment_m * ux
            joint_y_m -= segment_m * uy
        centre_x_m /= n
        centre_y_m /= n
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        return (self.x_m + c * centre_x_m - s * centre_y_m, self.y_m + s * centre_x_m + c * centre_y_m)

    def head_pose(self) -> tuple[float, ...]:
        """The head on the ground plane (this simulator has no heights): x, y, 0, its heading."""
        half = 0.5 * self.heading_rad
        return (self.x_m, self.y_m, 0.0, math.cos(half), 0.0, 0.0, math.sin(half))

    def truth(self) -> Truth:
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        toes = tuple((self.x_m + c * x - s * y, self.y_m + s * x + c * y, z)
                     for (x, y, _), z in zip(self._points[:2 * self.n], self._toe_z_m))
        return Truth(self.t_s, (self.x_m, self.y_m, self.heading_rad), toes, tuple(self.toe_load),
                     tuple(self.toe_touching), tuple(self.toe_folded), tuple(self.belly_load), tuple(self.sag))

    # ------------------------------------------------------------------ world
    def _advance(self, t_from: float, t_to: float) -> None:
        steps = max(1, math.ceil((t_to - t_from) / self.params.max_step_s - 1e-9))
        dt = (t_to - t_from) / steps
        for k in range(steps):
            self._step(dt)
            self.t_s = t_from + (k + 1) * dt

    def _step(self, dt: float) -> None:
        if self.torque:   # each servo moves toward its goal, at most its speed x dt
            self.present = [g if -r * dt <= g - a <= r * dt else (a + r * dt if g > a else a - r * dt)
                            for a, g, r in zip(self.present, self.goals, self._speed_rad_s)]
        old = self._points
        self._points = new = self._chain()
        self._ground_under_points()
        self._vertical()
        self._balance(old, new, dt)
        if not math.isfinite(self.x_m + self.y_m + self.heading_rad + sum(self.sag)):
            raise HalFault(f"kinematic simulator: the body pose is no longer a number at t = {self.t_s:.2f} s "
                           "(terrain or parameters beyond what it models)", "simulator")

    # ------------------------------------------------------------------ the plan view
    def _chain(self) -> list[tuple[float, float, float]]:
        """Head-frame (x, y) of every point, with each toe's forward offset in its module
        (for the retraction distance; 0 for a belly). Also sets the legs' pitches."""
        n, present = self.n, self.present
        segment_m, d_l_m, lateral_m = self._segment_m, self._d_l_m, self._pivot_lateral_m
        h_l1_m, h_l2_m, pitch_max_rad = self._h_l1_m, self._h_l2_m, self._leg_pitch_max_rad
        cable_ratio = self.params.cable_ratio
        left, right, belly = [], [], []
        self._leg_pitch_rad = leg_pitch_rad = [0.0] * (2 * n)
        joint_x_m = joint_y_m = module_heading_rad = 0.0
        for i in range(n):
            j = 4 * i
            if i:
                module_heading_rad += present[j]            # body_yaw_i turns module i (joint 1 nothing)
            ux, uy = math.cos(module_heading_rad), math.sin(module_heading_rad)
            pivot_x_m, pivot_y_m = joint_x_m - d_l_m * ux, joint_y_m - d_l_m * uy
            leg_yaw_rad = present[j + 2]
            sin_yaw, cos_yaw = math.sin(leg_yaw_rad), math.cos(leg_yaw_rad)
            # the cable pitches the left leg up for a positive lift, the right for a negative
            # one (it only pulls: the other leg stays at its stop)
            lift_rad = present[j + 3] * cable_ratio
            left_pitch_rad = min(lift_rad, pitch_max_rad) if lift_rad > 0.0 else 0.0
            right_pitch_rad = min(-lift_rad, pitch_max_rad) if lift_rad < 0.0 else 0.0
            leg_pitch_rad[i], leg_pitch_rad[n + i] = left_pitch_rad, right_pitch_rad
            left_reach_m = (h_l1_m * math.cos(left_pitch_rad) + h_l2_m * math.sin(left_pitch_rad)
                            if left_pitch_rad else h_l1_m)
            right_reach_m = (h_l1_m * math.cos(right_pitch_rad) + h_l2_m * math.sin(right_pitch_rad)
                             if right_pitch_rad else h_l1_m)
            fwd_m, out_m = left_reach_m * sin_yaw, lateral_m + left_reach_m * cos_yaw
            left.append((pivot_x_m + fwd_m * ux - out_m * uy, pivot_y_m + fwd_m * uy + out_m * ux, fwd_m))
            fwd_m, out_m = -right_reach_m * sin_yaw, lateral_m + right_reach_m * cos_yaw
            right.append((pivot_x_m + fwd_m * ux + out_m * uy, pivot_y_m + fwd_m * uy - out_m * ux, fwd_m))
            belly.append((pivot_x_m, pivot_y_m, 0.0))
            joint_x_m -= segment_m * ux
            joint_y_m -= segment_m * uy
        return left + right + belly

    def _ground_under_points(self) -> None:
        """Ground height under every point (terrain frame; the pose of the last step)."""
        terrain = self.terrain
        if getattr(terrain, "is_flat", False):
            return
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        x0_m, y0_m, block_m = self.x_m, self.y_m, terrain.block_m
        ground_m, cached_block, cached_height_m = self._ground_m, self._cached_block, self._cached_height_m
        for k, (x, y, _) in enumerate(self._points):
            wx, wy = x0_m + c * x - s * y, y0_m + s * x + c * y
            block = (math.floor(wx / block_m), math.floor(wy / block_m))
            if block != cached_block[k]:
                cached_block[k] = block
                cached_height_m[k] = terrain.height_m(wx, wy)
            ground_m[k] = cached_height_m[k]

    # ------------------------------------------------------------------ the vertical model
    # Every support's level below is a sag: how far the module must sag below its carried
    # plane for that support to touch (negative: the ground stands above it).
    def _vertical(self) -> None:
        """Sag, support loads, touch and fold of every module: docs/simulators.md, "The vertical model"."""
        h_l1_m, h_l2_m, sin, cos = self._h_l1_m, self._h_l2_m, math.sin, math.cos
        rise_m = [h_l1_m * sin(a) + h_l2_m * (1.0 - cos(a)) if a else 0.0 for a in self._leg_pitch_rad]
        planes_m = self._carried_planes_m(rise_m)
        heights_m, pitches_rad = pivot_offsets_m(self._segment_m, self._d_l_m, self.present[1::4])  # the chain's shape
        # module by module (the body of a method once; inlined: it runs 2N times a step)
        n, ground_m, h_l2_m, clearance_m = self.n, self._ground_m, self._h_l2_m, self._belly_clearance_m
        toe_stiffness_n_m, belly_stiffness_n_m, fold_force_n = (self._toe_stiffness_n_m, self._belly_stiffness_n_m,
                                                                self._fold_force_n)
        touching, points, sag, belly_load = self.toe_touching, self._points, self.sag, self.belly_load
        toe_load, toe_folded, touchdown_fwd_m, toe_z_m = self.toe_load, self.toe_folded, self._touchdown_fwd_m, \
            self._toe_z_m
        step_up, sag_of = self._step_up, self._sag_m
        for i, plane_m in enumerate(planes_m):
            # module i, its pivot drop_m below its plane and pitched by the chain's shape:
            # its sag, and the load, touch and fold of its belly and both toes
            drop_m = -heights_m[i]
            left, right = i, n + i
            # at zero sag: a lowered toe at its stop, the belly's lowest point (under the pivot)
            toe_stop_m = plane_m - drop_m + h_l2_m * (1.0 - cos(pitches_rad[i]))
            belly_level_m = plane_m + clearance_m - drop_m - ground_m[2 * n + i]
            rest_m = belly_level_m if belly_level_m < 0.0 else 0.0     # a high block under the belly lifts it
            left_level_m = toe_stop_m + rise_m[left] - ground_m[left]
            right_level_m = toe_stop_m + rise_m[right] - ground_m[right]
            # a toe whose ground stands above the module's level is taken up by its lower
            # link's tilt, or has to lift the module to stand (and then may fold)
            left_pushes = right_pushes = False
            if left_level_m < rest_m:
                left_level_m, left_pushes = step_up(left, left_level_m, rest_m)
            if right_level_m < rest_m:
                right_level_m, right_pushes = step_up(right, right_level_m, rest_m)
            sag_m, left_level_m, right_level_m = sag_of(belly_level_m, left_level_m, left_pushes,
                                                        right_level_m, right_pushes)
            sag[i] = sag_m
            belly_load[i] = belly_stiffness_n_m * (sag_m - belly_level_m) if sag_m > belly_level_m else 0.0
            for k, level_m in ((left, left_level_m), (right, right_level_m)):
                was_touching = touching[k]
                if level_m is None:                                  # folded: leans on its knee band
                    load_n, on, folded = fold_force_n, True, True
                else:
                    load_n = toe_stiffness_n_m * (sag_m - level_m) if sag_m > level_m else 0.0
                    on, folded = load_n > 0.0, False
                toe_load[k], touching[k], toe_folded[k] = load_n, on, folded
                if not (was_touching and on):
                    touchdown_fwd_m[k] = points[k][2]
                toe_z_m[k] = ground_m[k] if on else toe_stop_m - sag_m + rise_m[k]

    def _carried_planes_m(self, rise_m: list[float]) -> list[float]:
        """Per module, the height the rest of the chain carries it at: the mean ground under
        the lowered toes (rise below h_l) of it and its `support_neighbours` each side, or
        under their bellies where none is lowered."""
        n, reach, h_l_m, ground_m = self.n, self.params.support_neighbours, self._h_l_m, self._ground_m
        ground_sum_m, lowered = [0.0] * n, [0] * n
        for k in range(2 * n):
            if rise_m[k] < h_l_m:
                module = k if k < n else k - n
                ground_sum_m[module] += ground_m[k]
                lowered[module] += 1
        planes_m = []
        for i in range(n):
            first, end = (i - reach if i > reach else 0), (i + reach + 1 if i + reach + 1 < n else n)
            count = sum(lowered[first:end])
            planes_m.append(sum(ground_sum_m[first:end]) / count if count
                            else sum(ground_m[2 * n + first:2 * n + end]) / (end - first))
        return planes_m

    def _sag_m(self, belly_level_m: float, left_level_m: float, left_pushes: bool, right_level_m: float,
               right_pushes: bool) -> tuple[float, float | None, float | None]:
        """The sag at which the chain and the supports carry the module's weight, and the
        toes' levels after the knees that give way (a toe that would carry more than its
        knee holds folds: its level becomes None and it carries the band's force)."""
        weight_n, chain_n_m = self._weight_n, self._chain_stiffness_n_m
        toe_n_m, belly_n_m = self._toe_stiffness_n_m, self._belly_stiffness_n_m
        knee_hold_n, settle = self._knee_hold_n, self._settle
        carried_n = weight_n                                 # by the chain and the standing supports
        sag_m = weight_n / chain_n_m                         # hanging on the chain alone
        if belly_level_m < sag_m or (left_level_m < sag_m and right_level_m < sag_m):
            sag_m = settle(carried_n, ((belly_level_m, belly_n_m), (left_level_m, toe_n_m), (right_level_m, toe_n_m)))
        elif left_level_m < sag_m or right_level_m < sag_m:  # the usual case: one toe stands
            sag_m = (weight_n + toe_n_m * (left_level_m if left_level_m < right_level_m else right_level_m)) / \
                (chain_n_m + toe_n_m)
        while left_pushes or right_pushes:
            # a knee gives way when its toe would carry more than its band holds
            left_over = left_pushes and toe_n_m * (sag_m - left_level_m) > knee_hold_n
            right_over = right_pushes and toe_n_m * (sag_m - right_level_m) > knee_hold_n
            if not (left_over or right_over):
                break
            if left_over and (not right_over or left_level_m <= right_level_m):
                left_pushes, left_level_m = False, None
            else:
                right_pushes, right_level_m = False, None
            carried_n -= self._fold_force_n
            sag_m = settle(carried_n, [(level, k) for level, k in ((belly_level_m, belly_n_m), (left_level_m, toe_n_m),
                                                                   (right_level_m, toe_n_m)) if level is not None])
        return sag_m, left_level_m, right_level_m

    def _step_up(self, k: int, level_m: float, rest_m: float) -> tuple[float, bool]:
        """Toe k would touch at level_m, above the module's rest_m. The tilt of its lower
        link since touch-down takes up dh' = h_l2 (1 - cos(asin(D_s / h_l2))), the paper's
        step-up model; beyond that it must push the module up. Returns its support level and
        whether it pushes."""
        h_l2_m = self._h_l2_m
        retraction_m = self._touchdown_fwd_m[k] - self._points[k][2] if self.toe_touching[k] else 0.0   # D_s
        tilt = (retraction_m / h_l2_m if retraction_m < h_l2_m else 1.0) if retraction_m > 0.0 else 0.0
        slack_m = h_l2_m * (1.0 - math.sqrt(1.0 - tilt * tilt))
        return (level_m + slack_m, True) if level_m < rest_m - slack_m else (rest_m, False)

    def _settle(self, carried_n: float, supports) -> float:
        """Sag where the chain spring and the touching supports (level, stiffness) carry carried_n:
        the springs are piecewise linear, so this is exact."""
        stiffness_n_m, preload_n = self._chain_stiffness_n_m, 0.0
        sag_m = carried_n / stiffness_n_m
        near = [s for s in supports if s[0] < sag_m]     # the others cannot touch: the sag only shrinks
        if len(near) == 1:                                # the usual case: one standing toe
            level_m, k = near[0]
            return (carried_n + k * level_m) / (stiffness_n_m + k)
        for level_m, k in sorted(near):
            if level_m >= sag_m:
                break
            stiffness_n_m += k
            preload_n += k * level_m
            sag_m = (carried_n + preload_n) / stiffness_n_m
        return sag_m

    # ------------------------------------------------------------------ progress
    def _balance(self, old, new, dt: float) -> None:
        """Body velocity where the friction of all loaded points balances; move the pose."""
        p, n = self.params, self.n
        inv_dt = 1.0 / dt
        loaded = []               # (x, y) mid-step, own velocity, mu N of every loaded point
        for k, load_n in enumerate(self.toe_load + self.belly_load):
            if load_n > 0.0:
                (x0, y0, _), (x1, y1, _) = old[k], new[k]
                loaded.append((0.5 * (x0 + x1), 0.5 * (y0 + y1), (x1 - x0) * inv_dt, (y1 - y0) * inv_dt,
                               (p.mu_toe if k < 2 * n else p.mu_belly) * load_n))
        if not loaded:
            self._v = self._v_prev = [0.0, 0.0, 0.0]
            return
        # warm start: the last velocity extrapolated over one step (the gait is smooth)
        (vx, vy, w), (px, py, pw) = self._v, self._v_prev
        vx, vy, w = balance_velocity(loaded, (2.0 * vx - px, 2.0 * vy - py, 2.0 * w - pw), self._slip_eps2_m2_s2,
                                     (self._segment_m * n) ** 2)
        self._v_prev, self._v = self._v, [vx, vy, w]
        half = self.heading_rad + 0.5 * w * dt
        c, s = math.cos(half), math.sin(half)
        self.x_m += (c * vx - s * vy) * dt
        self.y_m += (s * vx + c * vy) * dt
        self.heading_rad += w * dt
