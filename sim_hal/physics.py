"""MuJoCo physics simulator behind the HAL: `PhysicsSim(board, terrain, seed, realtime, params)`.

The model is generated from the board (sim_hal/mjcf.py) with the physical parameters
of sim_hal/physics_params.py. Servos are position actuators with their stall torque
and no-load speed; the firmware's goals arrive at its loop rate and hold between
ticks while the physics steps at `params.timestep_s`. The toe touch sensor's normal
load becomes MPR121-like counts, and contact states come from the one HAL function
`contact_states`. Terrain: a plane when flat, otherwise the blocks of the shared
generator (sim_hal/terrain.py) as boxes, re-laid under the robot as it walks (a
square field around its centre, so there is no edge to walk off).

MuJoCo is imported only here, inside functions (the `physics` extra).
"""
from __future__ import annotations

import math

import numpy as np

from polypod.hal.interfaces import ContactReading, Hal, HalConfigError, contact_states
from polypod.sim.clock import VirtualClock
from polypod.sim.counts import counts_model
from polypod.sim.mjcf import block_window, build_mjcf, derive
from polypod.sim.physics_params import DEFAULT, PhysicsParams
from polypod.sim.terrain import Terrain, make_terrain

def _mujoco():
    try:
        import mujoco
    except ImportError:
        from polypod import install_hint
        raise HalConfigError(f"the physics simulator needs MuJoCo: {install_hint('physics')}") from None
    except RuntimeError as e:     # MuJoCo checks MUJOCO_GL when it is imported
        raise HalConfigError(f"MuJoCo did not load ({e}): unset MUJOCO_GL or set it to egl, osmesa or glfw") from None
    return mujoco


class _Joints:
    def __init__(self, sim: "PhysicsSim"):
        self._sim = sim

    def read(self):
        return self._sim.data.qpos[self._sim._joint_qadr].tolist()

    def write(self, goals_rad) -> None:
        sim = self._sim
        goals = np.asarray(goals_rad, dtype=float)
        if goals.shape != (sim._nu,):
            raise ValueError(f"expected {sim._nu} joint goals in board order, got {goals.shape}")
        clipped = np.clip(goals, sim._lo, sim._hi)
        hit = np.flatnonzero((clipped != goals) & ~sim._clamping)
        for k in hit:   # one event when a joint starts clamping, not one per tick
            sim.emit("clamp", joint=sim.board.joints[k].name, goal_rad=float(goals[k]))
        sim._clamping = clipped != goals
        sim.data.ctrl[:] = clipped


class _Contacts:
    def __init__(self, sim: "PhysicsSim"):
        self._sim = sim

    def read(self) -> ContactReading:
        counts, below = self._sim.toe_counts(), self._sim._contact_below
        return ContactReading(contact_states(counts, self._sim._thresholds, below), counts)


class PhysicsSim(Hal):
    """The robot of `board` in MuJoCo; time advances only when the firmware sleeps."""

    def __init__(self, board, terrain: "str | Terrain" = "flat", seed: int = 0, realtime: bool = False,
                 params: PhysicsParams | None = None):
        mj = _mujoco()
        self.params = params or DEFAULT
        self.seed = int(seed)
        self.terrain = make_terrain(terrain, seed) if isinstance(terrain, str) else terrain
        plain = self.terrain.is_flat and type(self.terrain).block_height_m is Terrain.block_height_m
        self.geometry = derive(board, self.params)
        self._block = self.terrain.block_m
        self.xml = build_mjcf(board, self.params, "plane" if plain else "boxes", self._block)
        self.model = mj.MjModel.from_xml_string(self.xml)
        self.data = mj.MjData(self.model)
        self._mj = mj
        name = lambda kind, n: mj.mj_name2id(self.model, kind, n)  # noqa: E731
        J, B, S = mj.mjtObj.mjOBJ_JOINT, mj.mjtObj.mjOBJ_BODY, mj.mjtObj.mjOBJ_SENSOR
        self._nu = len(board.joints)
        self._joint_qadr = np.array([self.model.jnt_qposadr[name(J, j.name)] for j in board.joints])
        self._lo = np.array([j.min_rad for j in board.joints])
        self._hi = np.array([j.max_rad for j in board.joints])
        self._clamping = np.zeros(self._nu, dtype=bool)
        self._thresholds = [leg.threshold_counts for leg in board.legs]
        self._touch_adr = np.array([self.model.sensor_adr[name(S, f"touch_{leg.name}")] for leg in board.legs])
        self._modules = np.array([name(B, f"module_{i}") for i in range(1, board.modules + 1)])
        self._head = name(B, "head")
        G = mj.mjtObj.mjOBJ_GEOM
        self._bellies = np.array([name(G, f"belly_{i}") for i in range(1, board.modules + 1)])
        self._lift_qadr = np.array([self.model.jnt_qposadr[name(J, f"lift_{leg.name}")] for leg in board.legs])
        self._knee_qadr = np.array([self.model.jnt_qposadr[name(J, f"knee_{leg.name}")] for leg in board.legs])
        self._toe_sites = np.array([name(mj.mjtObj.mjOBJ_SITE, f"toe_{leg.name}") for leg in board.legs])
        assemblies = [name(B, f"assembly_{i}") for i in range(1, board.modules + 1)]
        self._leg_pivots = np.array([assemblies[k % board.modules] for k in range(len(board.legs))])
        self._steps_per_s = 1.0 / self.params.timestep_s
        self._carry_s = 0.0
        p = self.params
        self._sensor = counts_model(board, self.seed, p.counts_suspended, p.counts_grounded, p.counts_noise)
        self._contact_below = board.sensors.model.contact_below
        self._full_load_n = p.toe_full_load_frac * (board.geometry.module_mass_kg
                                                    + 2 * board.geometry.leg_mass_kg) * 9.81
        # terrain: one mocap body with a k x k grid of boxes, centred on the block under the robot
        self._pool = None
        if not plain:
            k = block_window(board, self.params, self._block)
            self._pool = k
            self._terrain_mocap = self.model.body_mocapid[name(B, "terrain")]
            self._blk_geoms = np.array([[name(G, f"blk_{a}_{c}") for c in range(k)] for a in range(k)])
            self._centre_block: tuple[int, int] | None = None
        super().__init__(board=board, clock=VirtualClock(self._advance, realtime=realtime),
                         joints=_Joints(self), contacts=_Contacts(self), is_simulated=True)
        self._place()

    # ---------------------------------------------------------------- world
    def _lay_blocks(self, force: bool = False) -> None:
        """Centre the block grid on the block under the robot and set every box's top to its block's height."""
        if self._pool is None:
            return
        x, y = self.odometry_m()
        b = self._block
        c = (math.floor(x / b), math.floor(y / b))
        if not force and c == self._centre_block:
            return
        self._centre_block = c
        k, half, depth = self._pool, self._pool // 2, self.params.block_depth_m
        self.data.mocap_pos[self._terrain_mocap] = (c[0] * b, c[1] * b, 0.0)
        lo_x, lo_y = (c[0] - half + 0.5) * b, (c[1] - half + 0.5) * b     # block centres: no rounding at edges
        h, _, _ = self.terrain.heights_m(lo_x, lo_x + (k - 1) * b, lo_y, lo_y + (k - 1) * b)
        if np.abs(h).max() >= depth / 2.0 - 0.01:
            raise HalConfigError(f"terrain block heights reach {np.abs(h).max():.2f} m; the physics simulator "
                                 f"lays blocks within +-{depth / 2 - 0.01:.2f} m (params.block_depth_m)")
        self.model.geom_pos[self._blk_geoms, 2] = h - depth / 2.0

    def _place(self) -> None:
        """Drop the robot, straight and on its stops, just above the highest block under it, and let it rest."""
        mj, m, d, g = self._mj, self.model, self.data, self.geometry
        board = self.board
        lift = self.geometry.stance_lift_rad
        if self._pool is not None:
            length = board.modules * board.geometry.segment_length_m
            span = board.geometry.leg_pivot_lateral_m + g.leg_length_m
            top = float(self.terrain.heights_m(-length - 0.05, 0.05, -span, span)[0].max())
        else:
            top = 0.0
        d.qpos[0:3] = (0.0, 0.0, top + g.pivot_height_m + 0.003)
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[self._lift_qadr] = lift        # toes at the stance plane rather than h_l through it
        mj.mj_forward(m, d)
        self._lay_blocks(force=True)
        d.ctrl[:] = 0.0
        mj.mj_step(m, d, nstep=max(1, int(round(self.params.settle_s * self._steps_per_s))))
        d.time = 0.0
        mj.mj_forward(m, d)
        self._lay_blocks()

    def _advance(self, t_from: float, t_to: float) -> None:
        """Step the physics over [t_from, t_to] with the goals held (a remainder carries over)."""
        self._carry_s += (t_to - t_from)
        n = int(self._carry_s * self._steps_per_s + 1e-9)
        if n <= 0:
            return
        self._carry_s -= n / self._steps_per_s
        # re-lay blocks at least every ~0.1 s of walking: the robot moves < 1 block in that time
        chunk = max(1, int(0.1 * self._steps_per_s)) if self._pool is not None else n
        while n > 0:
            k = min(n, chunk)
            self._mj.mj_step(self.model, self.data, nstep=k)
            n -= k
            self._lay_blocks()

    # ---------------------------------------------------------------- sensors
    def toe_loads_n(self) -> list[float]:
        """Normal load (N) on each toe's touch site, legs in board order (L1..LN, R1..RN)."""
        return self.data.sensordata[self._touch_adr].tolist()

    def toe_counts(self) -> list[int]:
        """MPR121-like filtered counts (~220 suspended, ~3 pressed home, linear between, seeded noise)."""
        full, read = self._full_load_n, self._sensor.read
        return [read(f, full) for f in self.data.sensordata[self._touch_adr].tolist()]

    def legs_truth(self) -> dict[str, np.ndarray]:
        """What the toe sensors cannot tell, per leg in board order (L1..LN, R1..RN), for
        studies: `toe_m` (x, y, z of the toe's centre, terrain frame), `pivot_m` (its
        module's leg pivot, the shoulder bar's centre, same frame), `load_n` (the
        touch sensor's normal load), `knee_fold_rad` (0 = straight), `lift_rad` (the leg's
        rise off its stop), `toe_radius_m`."""
        d = self.data
        return {"toe_m": d.site_xpos[self._toe_sites].copy(), "pivot_m": d.xpos[self._leg_pivots].copy(),
                "load_n": d.sensordata[self._touch_adr].copy(),
                "knee_fold_rad": d.qpos[self._knee_qadr].copy(), "lift_rad": d.qpos[self._lift_qadr].copy(),
                "toe_radius_m": self.params.toe_radius_m}

    def odometry_m(self) -> tuple[float, float]:
        """Body centre: mean of the module centres (x along the initial heading, y to the left), metres,
        in the terrain frame (as the kinematic simulator reports it)."""
        xy = self.data.geom_xpos[self._bellies, :2].mean(axis=0)
        return float(xy[0]), float(xy[1])

    def head_pose(self) -> tuple[float, ...]:
        """The head body's position and orientation in the terrain frame."""
        return (*self.data.xpos[self._head].tolist(), *self.data.xquat[self._head].tolist())

    def health(self) -> dict:
        return {"sim_time_s": float(self.data.time)}
