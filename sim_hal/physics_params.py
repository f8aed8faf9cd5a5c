"""Every physical parameter of the MuJoCo simulator, in ONE place, each with its source.

The board (boards/*.toml) gives the robot's geometry, masses and servo models; this
file gives what a board does not: material, spring, contact and servo constants.
Sources are marked:

  paper     He et al. (the paper), or firmware/CONVENTIONS.md
  datasheet ROBOTIS e-manual figures (docs/hardware.md, "Servo models")
  estimate  a plausible value for the parts named, NOT measured: the simulator's
            predictions depend on it, which is why the sweep `polypod sim-study`
            exists. House rule: values the paper does not give may be identified from
            flat-ground speed and gamma against A_v at R_g = 0 only; rough-terrain
            results never set them.

Use `dataclasses.replace(DEFAULT, knee_stiffness_nm_per_rad=...)` for studies; the
dataclass is frozen so a run cannot change its own physics halfway.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from polypod.boards.servos import MODELS



@dataclass(frozen=True)
class PhysicsParams:
    # ---- integration
    timestep_s: float = 0.002
    # brief: the physics steps at 1 to 2 ms; 2 ms is stable with the contact and servo
    # stiffnesses below (contact time constant >= 2 steps, servo omega_n ~ 50 rad/s).
    solver_iterations: int = 20
    # estimate: Newton converges in a few iterations here; the cap bounds the worst tick.

    # ---- servos (position actuators: torque = clip(kp e, +-stall) - (stall / w0) qdot), each
    # with its model's stall torque and no-load speed from the catalogue (e-manual; `servo` below)
    servo_saturation_error_rad: float = math.radians(5.0)
    # estimate: position error at which a servo's P term reaches stall torque (AX-12A
    # compliance slope ~ a few degrees; the XL430's default gains are in the same range).
    servo_armature_kg_m2: float = 0.004
    # estimate: reflected rotor inertia, gear ratio^2 x rotor (254:1 AX-12A, 258.5:1
    # XL430 per datasheet; coreless rotor ~6e-8 kg m^2, not published).

    # ---- contact (MuJoCo soft contacts)
    toe_friction: float = 0.5
    # estimate: PLA toe on wood/MDF blocks, Coulomb mu ~0.4-0.6. Thrust in this robot is
    # the toes' Coulomb friction (paper, "Robot hardware design"); identify on flat ground.
    body_friction: float = 0.3
    # estimate: PLA belly and leg links sliding on wood, mu ~0.2-0.4.
    contact_time_constant_s: float = 0.01
    # estimate: MuJoCo solref time constant (>= 2 timesteps for stability); a 0.01 s
    # contact lets a loaded toe sink ~1 mm, about a PLA toe on painted wood blocks.
    contact_damping_ratio: float = 1.0          # estimate: critically damped, no bounce

    # ---- leg lift: a cable pulls the leg up, a rubber band holds it down on its stop
    lift_band_preload_frac: float = 0.5
    # estimate: band torque at the stop as a fraction of the torque one stance leg
    # carries on flat ground (the module's weight share). The band's stiffness follows
    # from the board: a stance leg on flat ground rises off its stop by the board's h_l
    # (its toe reaches h_l below the stance plane when unloaded; CONVENTIONS.md, "Model 2"). So
    # preload 1 would be a constant-force band, 0 a band with no pre-stretch.
    tip_height_at_max_pitch_m: float = 0.07
    # paper: "pitch up to a maximum angle of 60 deg (7 cm above the ground)": sets the
    # height of the leg pivot for the board's link lengths (sim_hal/mjcf.py).

    # ---- knee: a one-way hinge folding backward against a rubber band
    knee_preload_nm: float = 0.02
    # estimate: a size-32 rubber band (paper names it) pre-stretched to ~2 N on a ~1 cm
    # lever: it holds the leg straight in stance and folds under a toe force of
    # preload / h_l2 (~0.4 N for a 4.5 cm link), as a block face or swing drag gives.
    knee_stiffness_nm_per_rad: float = 0.02
    # estimate: the same band stretched further by folding (~50 N/m x (1 cm)^2 x 4).
    knee_max_fold_rad: float = math.radians(100.0)
    # estimate: the printed hinge lets the lower link fold to ~100 deg before the links touch.

    # ---- bodies
    shell_top_above_axis_m: float = 0.02
    # estimate: a module's shell runs from the belly (the board's belly_clearance_m) up
    # to this far above the body-joint axis (servos ~4 cm tall, axis near their middle).
    belly_length_frac: float = 0.9
    # estimate: the printed shell covers 90 % of a segment; the rest is the joint bracket.
    belly_half_width_frac: float = 0.8
    # estimate: shell half-width as a fraction of the board's leg_pivot_lateral_m.
    head_mass_kg: float = 0.02
    # estimate: joint 1 has no module in front; it moves a small head piece (the
    # 2XL430's front bracket and cables), taken out of module 1's mass.
    head_length_m: float = 0.03                 # estimate: the bracket's length
    leg_assembly_mass_kg: float = 0.03
    # estimate: the shoulder bar carrying both lift pivots (PLA + pulleys), taken out of
    # the module's mass so the board's module_mass_kg stays the module's total.
    leg_mass_split: tuple[float, float, float] = (0.45, 0.35, 0.20)
    # estimate: share of leg_mass_kg in the upper link, the lower link and the toe (sensor).
    toe_radius_m: float = 0.006                 # estimate: printed toe with electrode
    link_radius_m: float = 0.004                # estimate: leg link thickness

    # ---- toe sensor (the board's toe sensor's counts from the toe's normal load:
    # sim_hal/counts.py, shared with the kinematic simulator so both look alike to the firmware);
    # None = the board's toe sensor's own figure (boards/sensors.py), a number overrides it
    counts_suspended: float | None = None
    counts_grounded: float | None = None
    counts_noise: float | None = None
    toe_full_load_frac: float = 0.5
    # estimate: the toe's sprung plunger ("a slight range of linear motion", paper) is
    # fully pressed at this fraction of one module's weight (as the kinematic sim);
    # counts fall linearly with load up to it, so a light touch reads between (contact
    # below the board's threshold, 50 counts = 0.78 of it).

    # ---- start
    settle_s: float = 1.0
    # estimate: time the robot is let rest on the terrain, all joints at 0, before the
    # clock starts at 0 (it is dropped from just above the highest block under it).

    # ---- terrain (boxes that follow the robot: block edges exist, no side to walk off)
    terrain_margin_m: float = 0.05
    # design: blocks extend this far beyond the robot's reach around its centre; the
    # field is re-laid (whole blocks) whenever the centre enters another block, so it is
    # unbounded in x and y; the margin covers the walk between checks (0.1 s).
    block_depth_m: float = 1.0
    # design: every block is a box this tall (no holes); block tops must lie within
    # +-depth/2 of z = 0 (a bigger height grid is refused with a one-line error).

    @staticmethod
    def servo(model: str) -> tuple[float, float]:
        """(stall torque N m, no-load speed rad/s) of a servo model of the board: its
        catalogue record's, at the supply the e-manual gives them for."""
        m = MODELS[model]
        return m.stall_torque_nm, math.radians(m.speed_deg_s)


DEFAULT = PhysicsParams()
