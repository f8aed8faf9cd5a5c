"""A virtual robot with a body and a ground: the emulated servos and toe chips of
`VirtualRobot`, moved by the MuJoCo model of the board on the wall clock
(`polypod emulate --physics`).

What is the emulators' own and what is the world's:
- the servos keep their control tables, protocol and faults (dynamixel_emulator.py).
  Each joint is driven by the servo's own position controller as its table sets it:
  torque on or off (off: limp), the P gain (X series: Position P Gain against its
  factory value; AX: the compliance slope against its factory 32), the torque cap
  (AX: Torque Limit; X: PWM Limit against its factory 885), and a goal approached at
  the profile velocity (X: Profile Velocity, AX: Moving Speed; 0 = at once). Present
  position, speed and load come from the model; a joint held at its torque cap for
  OVERLOAD_S raises the servo's own overload error, which its shutdown bits act on.
- the toes read how far each toe's touch sensor is loaded in the model: unloaded is
  in the air, `toe_full_load_frac` of a module's weight pressed home (the same rule
  and parameter as the physics simulator's toes), through the chip models.
- the body and the ground are the physics simulator's model (sim_hal/physics.py), so
  a walk here and in `--sim physics` meet the same world; the hardware path between
  (protocol, timing, orientations, offsets, calibration) is what differs.

The true horn offsets (each servo's horn seated off its centre, as on a real robot)
turn a servo's ticks into the model's joint angle: angle = (ticks - centre) /
(orientation x ticks a radian) - offset, the inverse of what the firmware writes.
The calibration file the emulator writes holds them, as `calibrate zero` would find.

Motion capture: every FEED_PERIOD_S the head's pose goes to DIR/pose, the live feed
`run --hardware --mocap DIR/pose` reads (hal/mocap.py). A walk is the span from the
first servo's torque on to the last one's torque off; when it ends, its true body pose
(its last 10 minutes, for a longer walk) goes to the tracking file (time_s,
unix_time_s, x_m, y_m, z_m, yaw_deg; as `experiment --hardware --tracking` reads) and
the robot is put back at the start, straight: the operator's hands between trials.
`experiment --prompts auto` asks for a placement before each walk on its trial's
terrain seed (the file `place_request` names, "seed N", taken away once the robot
stands there), so each trial, and each attempt at it, walks the ground that a
simulator's trial of that seed walks.
"""
from __future__ import annotations

import math
import os
import sys
import threading
from collections import deque
import time
from pathlib import Path

import numpy as np

from polypod.emulators import serve_promptly
from polypod.emulators.dynamixel_emulator import AX, XL
from polypod.emulators.robot import VirtualRobot

STEP_PERIOD_S = 0.002       # the world is stepped to the wall clock this often (a servo's own loop is ~1 kHz)
OVERLOAD_S = 2.0            # ASSUMPTION: a servo stalled at its torque cap this long reports overload (e-manual:
                            # "persistent load exceeding its maximum output"; the time is not given)
STALLED_FRAC = 0.1          # ASSUMPTION: "stalled" = turning slower than this fraction of its no-load speed
BACKDRIVE_FRAC = 0.1        # ASSUMPTION: with torque off, the gear train (~250:1) holds a joint up to this
                            # fraction of its stall torque (AX-12A ~0.15 N m by hand); with torque on, the
                            # servo's own controller, as in the physics simulator, and no such friction
MAX_LAG_S = 0.25            # the world this far behind the wall clock: the machine cannot keep up, stop
TRACK_PERIOD_S = 0.01       # motion-capture samples at 100 Hz
MAX_TRACK_SAMPLES = 60_000  # a walk's track keeps its last 10 minutes (a service walks for days)
FEED_PERIOD_S = 0.02        # the live pose file (hal/mocap.py's feed) rewritten at 50 Hz
ASK_PERIOD_S = 0.05         # how often it looks for a placement request
AX_FACTORY_SLOPE = 32       # AX compliance slope, factory value (e-manual)
X_FACTORY_PWM = 885         # X series PWM Limit, factory value (e-manual)


def place_request(tracking) -> Path:
    """Where `experiment --prompts auto` asks for a placement: beside the tracking file."""
    return Path(tracking).with_suffix(".place")


class WorldBehind(RuntimeError):
    """The physics could not be stepped as fast as the wall clock."""


class PhysicsRobot(VirtualRobot):
    """`VirtualRobot` whose servos and toes are the MuJoCo model's. `terrain`: a terrain
    spec as `polypod run --terrain` takes; `seed`: its seed until a placement asks for
    another (and the toe chips' noise); `params`:
    the model's PhysicsParams; `world_overrides`: board overrides that change the
    world's robot only (a robot unlike its board: `KEY=VALUE` strings);
    `horn_offsets_rad`: {joint name: true horn offset}; `tracking`: the tracking file."""

    def __init__(self, board, directory, seed: int = 0, terrain: str = "flat", params=None, world_overrides=(),
                 horn_offsets_rad=None, tracking=None):
        super().__init__(board, directory, seed)
        from polypod.boards import load_board
        from polypod.sim.physics import PhysicsSim
        from polypod.sim.terrain import make_terrain
        self.terrain_spec, self.terrain_seed = terrain, int(seed)
        body = load_board(board.path, tuple(world_overrides)) if world_overrides else board
        self.world = PhysicsSim(body, make_terrain(terrain, seed), seed, params=params)
        self.placements = 0
        self.terrain_now = f"terrain {terrain}, seed {seed}"
        self.horn_offsets_rad = {j.name: 0.0 for j in board.joints} | dict(horn_offsets_rad or {})
        self.tracking = Path(tracking) if tracking else self.directory / "tracking.csv"
        self.pose_file = self.directory / "pose"          # the live feed: `run --hardware --mocap DIR/pose`
        self.place_request = place_request(self.tracking)
        self._asked_s = 0.0
        self._fed_s = -math.inf
        m = self.world.model
        mj = self.world._mj            # MuJoCo, imported by the simulator (or a one-line error there)
        self._dof = np.array([m.jnt_dofadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, j.name)] for j in board.joints])
        n = len(board.joints)
        self._kp = m.actuator_gainprm[:, 0].copy()       # the model's servo at its factory gain
        self._tau = m.actuator_forcerange[:, 1].copy()   # and its stall torque
        self._w0 = np.array([self.world.params.servo(j.model)[1] for j in board.joints])   # no-load speed
        # each servo's controller as its table sets it (table_changed), model angles
        self._on, self._goal, self._gain = np.zeros(n, bool), np.zeros(n), np.zeros(n)
        self._cap, self._speed = np.zeros(n), np.full(n, np.inf)
        self._target, self._saturated_s = np.zeros(n), np.zeros(n)
        # per joint in board order (= the model's actuator order): ticks a radian x orientation, offset
        by_id = {s.id: s for s in self.servos}
        self._servos = [by_id[j.id] for j in board.joints]
        self._index = {id(s): k for k, s in enumerate(self._servos)}
        self._scale = np.array([j.orientation * by_id[j.id].spec.ticks_per_deg * 180.0 / math.pi
                                for j in board.joints])
        self._offset = np.array([self.horn_offsets_rad[j.name] for j in board.joints])
        self._inv_full_load = 1.0 / self.world._full_load_n
        self._snapshot()
        for s in self._servos:
            s.body = self
            self.table_changed(s)
            s._advance()
        self._walking = False
        self._track: deque = deque(maxlen=MAX_TRACK_SAMPLES)         # (t, x, y, z, yaw) of the walk
        self._joint_track: deque = deque(maxlen=MAX_TRACK_SAMPLES)   # each sample's true joint angles
        self._walk_unix_s = self._walk_sim_s = 0.0
        self._unwritable: set = set()
        self._stop = threading.Event()
        self._thread = None
        self.failure: str | None = None      # why the world stopped (it could not keep up)
        self.failed = threading.Event()
        # what `report()` says: the world's lag behind the wall clock and the time stepping took
        self._lags_s: deque = deque(maxlen=30_000)         # the last minute's, at STEP_PERIOD_S
        self._lag_max_s = 0.0
        self._stepped_sim_s = self._stepping_wall_s = 0.0
        self._busy = 0.0           # share of the wall clock spent stepping, of the last few steps

    # ---------------------------------------------------------------- lifecycle
    def __enter__(self) -> "PhysicsRobot":
        super().__enter__()
        self._thread = threading.Thread(target=self._run, name="physics", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        super().__exit__(*exc)

    def calibration_text(self) -> str:
        """What `calibrate zero` and `contacts` would find on this robot: its true horn offsets."""
        from polypod.boards import format_calibration
        sensor = self.board.sensors.model
        return format_calibration(
            {name: math.degrees(v) for name, v in self.horn_offsets_rad.items()},
            {leg.name: sensor.default_threshold_counts for leg in self.board.legs},
            {"board": self.board.name, "tool": "polypod emulate --physics"}, sensor.contact_below)

    # ---------------------------------------------------------------- the world's clock
    def _run(self) -> None:
        serve_promptly()
        last = time.monotonic()
        try:
            while not self._stop.wait(STEP_PERIOD_S):
                now = time.monotonic()
                lag = now - last
                # behind and busy: the stepping itself takes the wall clock (a pause of the
                # whole process, also behind, is caught up in one step and only reported)
                if lag > MAX_LAG_S and self._busy > 0.9:
                    raise WorldBehind(f"the physics fell {lag:.2f} s behind the wall clock (it steps at "
                                      f"{self.real_time_factor():.1f}x real time on this machine): this machine "
                                      "cannot keep up; stop what else runs on it or emulate a smaller board")
                self._lags_s.append(lag)
                self._lag_max_s = max(self._lag_max_s, lag)
                placed = self.step(lag)
                took = time.monotonic() - now
                self._stepping_wall_s += took
                if not placed:     # the last few steps' share of the wall clock they covered
                    self._busy = 0.5 * self._busy + 0.5 * min(1.0, took / max(lag, 1e-6))
                last = time.monotonic() if placed else now    # the hands' time is not the world's
        except WorldBehind as e:
            self.failure = str(e)
            self.failed.set()

    def real_time_factor(self) -> float:
        """Simulated seconds stepped per wall-clock second spent stepping (1 = just keeps up)."""
        return self._stepped_sim_s / self._stepping_wall_s if self._stepping_wall_s else math.inf

    def report(self) -> str:
        """One line on how the world kept up so far."""
        lags = np.array(self._lags_s or [0.0]) * 1e3
        return (f"physics: real-time factor {self.real_time_factor():.1f}, lag behind the wall clock median "
                f"{np.median(lags):.1f} ms, p99 {np.percentile(lags, 99):.1f} ms (the last minute), max "
                f"{1e3 * self._lag_max_s:.1f} ms")

    def step(self, dt_s: float) -> bool:
        """The world `dt_s` further under the servos' controllers, then what the servos
        and toes report from it, overloads, the walk's track. True if a walk ended and
        the robot was put back at the start."""
        m, d, on = self.world.model, self.world.data, self._on
        reach = self._speed * dt_s                    # the profile: toward the goal at that speed
        self._target = np.where(on, self._target + np.clip(self._goal - self._target, -reach, reach), self._q)
        kp = self._kp * self._gain * on
        cap = self._tau * self._cap * on
        m.actuator_gainprm[:, 0] = kp
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_forcerange[:, 0], m.actuator_forcerange[:, 1] = -cap, cap
        m.dof_frictionloss[self._dof] = np.where(on, 0.0, BACKDRIVE_FRAC * self._tau)
        d.ctrl[:] = self._target
        self.world._advance(0.0, dt_s)
        self._stepped_sim_s += dt_s
        self._snapshot()
        held = (cap > 0.0) & (np.abs(self._force) >= 0.98 * cap) & (np.abs(self._qd) < STALLED_FRAC * self._w0)
        self._saturated_s = np.where(held, self._saturated_s + dt_s, 0.0)
        for k in np.flatnonzero(self._saturated_s >= OVERLOAD_S):
            with self.emulator.lock:
                s = self._servos[k]
                s.hardware_error = s.hardware_error | 0x20     # overload: bit 5 in both protocols
            self._saturated_s[k] = 0.0
        if self._stepped_sim_s - self._fed_s >= FEED_PERIOD_S:
            self._fed_s = self._stepped_sim_s
            self._feed()
        return self._follow_walk(bool(on.any())) or self._asked_to_place()

    def _feed(self) -> None:
        """The head's pose now, as a motion-capture feed line, renamed into place whole (at
        50 Hz: no fsync, a feed line is stale in half a second anyway)."""
        line = f"{time.time():.4f} " + " ".join(f"{v:.5f}" for v in self.world.head_pose()) + "\n"
        tmp = self.pose_file.with_name(f".{self.pose_file.name}.tmp")
        try:
            tmp.write_text(line, encoding="ascii")
            os.replace(tmp, self.pose_file)
        except OSError as e:
            self._cannot_write(self.pose_file, e)

    def _cannot_write(self, path, error) -> None:
        """A file of the robot's own that cannot be written: said once; the world steps on."""
        if path not in self._unwritable:
            self._unwritable.add(path)
            print(f"polypod emulate: {path}: cannot write it ({getattr(error, 'strerror', None) or error}); the "
                  "robot walks on without it", file=sys.stderr, flush=True)

    def _snapshot(self) -> None:
        """What the servos and toes read until the next step (arrays replaced whole)."""
        w, d = self.world, self.world.data
        self._q, self._qd = d.qpos[w._joint_qadr].copy(), d.qvel[self._dof].copy()
        self._force, self._loads = d.actuator_force.copy(), d.sensordata[w._touch_adr].copy()

    # ---------------------------------------------------------------- what a servo asks of its body
    def table_changed(self, s) -> None:
        """Servo s's table was written: its position controller as the table sets it now."""
        k, t = self._index[id(s)], s.table
        if s.ax:
            gain = AX_FACTORY_SLOPE / max(t[AX.SLOPE_CW], t[AX.SLOPE_CCW], 1)
            cap = s._get(AX.TORQUE_LIMIT, 2) / 1023.0
            rpm = s._get(AX.SPEED, 2) * AX.SPEED_UNIT_RPM
        else:
            factory = s.spec.reset.get(XL.P_GAIN, 0) | s.spec.reset.get(XL.P_GAIN + 1, 0) << 8
            gain = s._get(XL.P_GAIN, 2) / factory if factory else 1.0
            cap = min(1.0, s._get(XL.PWM_LIMIT, 2) / X_FACTORY_PWM)
            rpm = s._get(XL.PROFILE_VEL, 4) * XL.SPEED_UNIT_RPM
        self._on[k] = s.torque_on
        self._goal[k] = (s.goal_ticks - s.centre_ticks) / self._scale[k] - self._offset[k]
        self._gain[k], self._cap[k] = gain, cap
        self._speed[k] = rpm * 2 * math.pi / 60 if rpm > 0 else np.inf

    def present(self, s) -> None:
        """Servo s is read: its present position, speed and load from the world."""
        k = self._index[id(s)]
        scale = self._scale[k]
        s._pos = min(1023 if s.ax else 4095, max(0, round(s.centre_ticks + scale * (self._q[k] + self._offset[k]))))
        rpm = float(self._qd[k]) * (1.0 if scale > 0 else -1.0) * 60 / (2 * math.pi)
        load = max(-1.0, min(1.0, float(self._force[k]) / self._tau[k])) * (1.0 if scale > 0 else -1.0)   # of stall
        if s.ax:       # Present Speed / Load: 10-bit magnitude, bit 10 set turning clockwise
            s._set(AX.PRESENT_SPEED, 2, min(1023, round(abs(rpm) / AX.SPEED_UNIT_RPM)) | (1024 if rpm < 0 else 0))
            s._set(AX.PRESENT_LOAD, 2, min(1023, round(abs(load) * 1023)) | (1024 if load < 0 else 0))
        else:          # Present Velocity (0.229 rpm), Present Load (0.1 %), signed
            s._set(XL.PRESENT_VELOCITY, 4, round(rpm / XL.SPEED_UNIT_RPM))
            s._set(XL.PRESENT_LOAD, 2, round(load * 1000))

    def toe_up(self, k: int) -> float:
        f = self._loads[k] * self._inv_full_load
        return 1.0 - (f if f < 1.0 else 1.0) if f > 0.0 else 1.0

    # ---------------------------------------------------------------- walks
    def _follow_walk(self, torque_on: bool) -> bool:
        if torque_on and not self._walking:
            self._walking, self._walk_unix_s = True, time.time()
            self._track.clear()
            self._joint_track.clear()
            self._walk_sim_s = self._stepped_sim_s
        if self._walking:
            t = self._stepped_sim_s - self._walk_sim_s        # the world's time: the wall clock's, stepped
            if not self._track or t - self._track[-1][0] >= TRACK_PERIOD_S:
                self._track.append((t, *self.pose()))
                self._joint_track.append(self._q.copy())
        if self._walking and not torque_on:
            self._walking = False
            self._write_track()
            self.place()
            return True
        return False

    def pose(self) -> tuple[float, float, float, float]:
        """The body's true pose: centre x, y, z (m, the terrain frame; x along the start
        heading) and its heading, tail to head (deg)."""
        w = self.world
        x, y = w.odometry_m()
        xyz = w.data.xpos[w._modules]
        z = float(xyz[:, 2].mean())
        ahead = xyz[0] - xyz[-1]
        return x, y, z, math.degrees(math.atan2(ahead[1], ahead[0]))

    @property
    def joints_file(self) -> Path:
        """Beside the tracking file: each walk's true joint angles (what no robot can tell)."""
        return self.tracking.with_name(self.tracking.stem + ".joints.csv")

    def _write_track(self) -> None:
        began = f"the walk that began at Unix time {self._walk_unix_s:.3f} ({self.terrain_now})"
        lines = [f"# polypod emulate --physics: the true body pose of {began}\n",
                 "time_s,unix_time_s,x_m,y_m,z_m,yaw_deg\n"]
        lines += [f"{t:.3f},{self._walk_unix_s + t:.3f},{x:.5f},{y:.5f},{z:.5f},{yaw:.2f}\n"
                  for t, x, y, z, yaw in self._track]
        names = ",".join(f"{j.name}_deg" for j in self.board.joints)
        joints = [f"# polypod emulate --physics: each joint's true angle (the model's, degrees) in {began}\n",
                  f"time_s,{names}\n"]
        joints += [f"{t[0]:.3f}," + ",".join(f"{math.degrees(v):.2f}" for v in q) + "\n"
                   for t, q in zip(self._track, self._joint_track)]
        from polypod.boards.files import write_atomic
        for path, text in ((self.joints_file, joints), (self.tracking, lines)):    # the track last: it says done
            try:
                write_atomic(path, "".join(text))
            except (OSError, ValueError) as e:
                self._cannot_write(path, e)

    def _asked_to_place(self) -> bool:
        """A placement asked for (`experiment --prompts auto`) while no walk goes on:
        done on the seed it names, and the request taken away. True if placed."""
        if self._walking or self._stepped_sim_s - self._asked_s < ASK_PERIOD_S:
            return False
        self._asked_s = self._stepped_sim_s
        try:
            words = self.place_request.read_text(encoding="ascii").split()
        except (OSError, UnicodeDecodeError):
            return False
        if len(words) == 2 and words[0] == "seed" and words[1].isdigit():
            self.place(int(words[1]))
        self.place_request.unlink(missing_ok=True)     # done, or not a request: either way, answered
        return True

    def place(self, seed: int | None = None) -> None:
        """What the hands do between walks: the robot back at the start, straight (held
        so while it settles), on the terrain of `seed` (None: the same as before); a
        servo that shut down on a hardware error power-cycled."""
        self.placements += 1
        self.terrain_seed = self.terrain_seed if seed is None else seed
        from polypod.sim.terrain import make_terrain
        self.world.terrain = make_terrain(self.terrain_spec, self.terrain_seed)
        self.terrain_now = f"terrain {self.terrain_spec}, seed {self.terrain_seed}"
        m = self.world.model
        m.actuator_gainprm[:, 0], m.actuator_biasprm[:, 1] = self._kp, -self._kp
        m.actuator_forcerange[:, 0], m.actuator_forcerange[:, 1] = -self._tau, self._tau
        self.world._place()
        self._snapshot()
        with self.emulator.lock:
            for s in self._servos:
                if s.hardware_error:
                    s.hardware_error = 0
                    if s.ax:
                        s._set(AX.TORQUE_LIMIT, 2, s._get(AX.MAX_TORQUE, 2))
                    else:
                        s.reboot()
                s._advance()
