"""The robot as a URDF model, from the board: what ROS (robot_state_publisher, rviz),
Foxglove's 3D panel and most robotics libraries read.

The same robot as the MJCF model (sim_hal/mjcf.py): the bodies, their places, shapes
and masses come from its `shape`, so the two files cannot drift apart. The frame and
the joints' signs are the MJCF model's (see its docstring); the root link is the
head. URDF gives each joint its own link, so between body_yaw_i and body_pitch_i (the
two axes of one 2XL430) sits `yaw_i`, a stage of 1 g taken out of module i's shell
as the lift drum's is: tools refuse a moving link without mass.

Joints: the board's 4 per module, with the board's limits, the servo's stall torque
as `effort` and its no-load speed as `velocity`, and per leg two passive joints the
model has but the board does not drive: `lift_Si` (the leg's pitch on its pivot, 0 on
its stop up to the board's maximum) and `knee_Si` (the one-way knee). What URDF cannot
say is left out: the cable that lets leg_lift_i pull the left leg up (positive) or the
right (negative), the rubber bands, contact and friction; the physics simulator has
them. So a publisher of joint states gives, besides the board's joints, lift_Li =
max(0, leg_lift_i) and lift_Ri = max(0, -leg_lift_i) (the cable holds a leg at least
as high as the drum; an unloaded leg rests on its stop) and every knee 0. Each leg
ends in `toe_Si`, a frame without mass fixed at the centre of the toe sphere, where its
contact electrode is: the URDF's only fixed joints, so a recording's /tf_static.

Inertias are the MJCF geoms' as MuJoCo computes them (uniform solids: box, capsule,
sphere), so both models weigh alike body by body. Text only: no URDF library needed.
"""
from __future__ import annotations

import math

from polypod.sim.mjcf import SERVO_AXES, STAGE_INERTIA_KG_M2, STAGE_MASS_KG, num, nums, shape
from polypod.sim.physics_params import DEFAULT, PhysicsParams

Vec = tuple[float, float, float]
Mat = tuple[Vec, Vec, Vec]


# ---------------------------------------------------------------- inertia of uniform solids
def _diag(a: float, b: float, c: float) -> Mat:
    return ((a, 0.0, 0.0), (0.0, b, 0.0), (0.0, 0.0, c))


def box_inertia(m: float, half: Vec) -> Mat:
    a, b, c = (h * h for h in half)
    return _diag(m * (b + c) / 3.0, m * (a + c) / 3.0, m * (a + b) / 3.0)


def sphere_inertia(m: float, r: float) -> Mat:
    return _diag(*[0.4 * m * r * r] * 3)


def capsule_inertia(m: float, r: float, axis: Vec, length: float) -> Mat:
    """About its centre: a cylinder of `length` along the unit `axis` and two hemispheres,
    the mass split by volume (MuJoCo's capsule)."""
    v_cyl, v_sph = length, 4.0 * r / 3.0          # volumes over pi r^2
    m_cyl, m_sph = m * v_cyl / (v_cyl + v_sph), m * v_sph / (v_cyl + v_sph)
    along = m_cyl * r * r / 2.0 + m_sph * 0.4 * r * r
    across = (m_cyl * (length * length / 12.0 + r * r / 4.0)
              + m_sph * (0.4 * r * r + length * length / 4.0 + 3.0 * length * r / 8.0))
    return tuple(tuple(across * (i == j) + (along - across) * axis[i] * axis[j] for j in range(3))
                 for i in range(3))


def combine(parts: list[tuple[float, Vec, Mat]]) -> tuple[float, Vec, Mat]:
    """(mass, centre, inertia about the centre) of solids given the same way (parallel axes)."""
    m = sum(p[0] for p in parts)
    com = tuple(sum(p[0] * p[1][k] for p in parts) / m for k in range(3))
    total = [[0.0] * 3 for _ in range(3)]
    for mi, ci, ii in parts:
        d = [ci[k] - com[k] for k in range(3)]
        dd = sum(x * x for x in d)
        for i in range(3):
            for j in range(3):
                total[i][j] += ii[i][j] + mi * (dd * (i == j) - d[i] * d[j])
    return m, com, tuple(tuple(row) for row in total)


# ---------------------------------------------------------------- the file
def _inertial(m: float, com: Vec, inertia: Mat) -> str:
    (xx, xy, xz), (_, yy, yz), (_, _, zz) = inertia
    return (f'<inertial><origin xyz="{nums(*com)}"/><mass value="{num(m)}"/>'
            f'<inertia ixx="{num(xx)}" ixy="{num(xy)}" ixz="{num(xz)}" iyy="{num(yy)}" iyz="{num(yz)}" '
            f'izz="{num(zz)}"/></inertial>')


def _shapes(geoms: list[tuple[str, str, str]]) -> str:
    """A visual and an identical collision per (geometry, origin, material)."""
    out = []
    for geometry, origin, material in geoms:
        out.append(f'<visual>{origin}{geometry}<material name="{material}"/></visual>')
        out.append(f'<collision>{origin}{geometry}</collision>')
    return "".join(out)


def _link(name: str, inertial: str, geoms: list[tuple[str, str, str]] = ()) -> str:
    return f'  <link name="{name}">{inertial}{_shapes(list(geoms))}</link>\n'


def _joint(name: str, parent: str, child: str, xyz: Vec, axis: Vec, lo: float, hi: float, effort: float,
           velocity: float, damping: float) -> str:
    return (f'  <joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{nums(*xyz)}" rpy="0 0 0"/><axis xyz="{nums(*axis)}"/>'
            f'<limit lower="{num(lo)}" upper="{num(hi)}" effort="{num(effort)}" velocity="{num(velocity)}"/>'
            f'<dynamics damping="{num(damping)}"/></joint>\n')


def _cylinder_along(start: Vec, end: Vec, r: float) -> tuple[str, str]:
    """(geometry, origin) of a cylinder from `start` to `end` in the y-z plane (a leg link):
    URDF cylinders lie along their frame's z, turned here about x onto the link."""
    d = [e - s for s, e in zip(start, end)]
    length = math.sqrt(sum(x * x for x in d))
    roll = math.atan2(-d[1], d[2])      # R_x(roll) z = (0, -sin roll, cos roll) = d / |d|
    centre = tuple((s + e) / 2.0 for s, e in zip(start, end))
    return (f'<geometry><cylinder radius="{num(r)}" length="{num(length)}"/></geometry>',
            f'<origin xyz="{nums(*centre)}" rpy="{nums(roll, 0, 0)}"/>')


def _box(centre: Vec, half: Vec) -> tuple[str, str]:
    return (f'<geometry><box size="{nums(*(2 * h for h in half))}"/></geometry>',
            f'<origin xyz="{nums(*centre)}" rpy="0 0 0"/>')


def build_urdf(board, p: PhysicsParams = DEFAULT) -> str:
    """URDF text of the board's robot (see the module docstring)."""
    sh = shape(board, p)
    joints = {j.name: j for j in board.joints}
    zero = (0.0, 0.0, 0.0)
    stage = _inertial(STAGE_MASS_KG, zero, _diag(*[STAGE_INERTIA_KG_M2] * 3))
    links, js = [], []

    def servo(name: str, parent: str, child: str, xyz: Vec) -> None:
        j = joints[name]
        tau, w0 = p.servo(j.model)
        # damping stall / w0: the servo's back-EMF line, as in the MJCF model
        js.append(_joint(name, parent, child, xyz, SERVO_AXES[j.role], j.min_rad, j.max_rad, tau, w0, tau / w0))

    links.append(_link("head", _inertial(sh.head_mass_kg, sh.head_centre, box_inertia(sh.head_mass_kg, sh.head_half)),
                       [(*_box(sh.head_centre, sh.head_half), "shell")]))
    for i in range(1, sh.modules + 1):
        parent = "head" if i == 1 else f"module_{i - 1}"
        servo(f"body_yaw_{i}", parent, f"yaw_{i}", zero if i == 1 else (-sh.segment_m, 0.0, 0.0))
        links.append(_link(f"yaw_{i}", stage))
        servo(f"body_pitch_{i}", f"yaw_{i}", f"module_{i}", zero)
        belly = sh.belly_mass_kg(i) - STAGE_MASS_KG            # the yaw stage's gram
        links.append(_link(f"module_{i}", _inertial(belly, sh.belly_centre, box_inertia(belly, sh.belly_half)),
                           [(*_box(sh.belly_centre, sh.belly_half), "shell")]))
        servo(f"leg_lift_{i}", f"module_{i}", f"drum_{i}", (-sh.d_l_m, 0.0, 0.0))
        links.append(_link(f"drum_{i}", stage))
        servo(f"leg_yaw_{i}", f"module_{i}", f"assembly_{i}", (-sh.d_l_m, 0.0, 0.0))
        links.append(_link(f"assembly_{i}", _inertial(sh.bar_mass_kg, zero, box_inertia(sh.bar_mass_kg, sh.bar_half)),
                           [(*_box(zero, sh.bar_half), "shell")]))
        for lg in sh.legs:
            leg = f"{lg.side}{i}"
            r = sh.link_radius_m
            l1 = math.sqrt(sum(x * x for x in lg.knee))
            l2 = math.sqrt(sum(x * x for x in lg.toe))
            js.append(_joint(f"lift_{leg}", f"assembly_{i}", f"upper_{leg}", lg.pivot, lg.lift_axis,
                             *sh.lift_range_rad, 0.0, 0.0, 0.002))
            upper = capsule_inertia(sh.upper_mass_kg, r, tuple(x / l1 for x in lg.knee), l1)
            links.append(_link(f"upper_{leg}", _inertial(sh.upper_mass_kg, tuple(x / 2 for x in lg.knee), upper),
                               [(*_cylinder_along(zero, lg.knee, r), "leg")]))
            js.append(_joint(f"knee_{leg}", f"upper_{leg}", f"lower_{leg}", lg.knee, lg.knee_axis,
                             *sh.knee_range_rad, 0.0, 0.0, 0.001))
            lower = combine([(sh.lower_mass_kg, tuple(x / 2 for x in lg.toe),
                              capsule_inertia(sh.lower_mass_kg, r, tuple(x / l2 for x in lg.toe), l2)),
                             (sh.toe_mass_kg, lg.toe, sphere_inertia(sh.toe_mass_kg, sh.toe_radius_m))])
            toe = (f'<geometry><sphere radius="{num(sh.toe_radius_m)}"/></geometry>',
                   f'<origin xyz="{nums(*lg.toe)}" rpy="0 0 0"/>')
            links.append(_link(f"lower_{leg}", _inertial(*lower),
                               [(*_cylinder_along(zero, lg.toe, r), "leg"), (*toe, "toe")]))
            links.append(f'  <link name="toe_{leg}"/>\n')
            js.append(f'  <joint name="toe_{leg}" type="fixed"><parent link="lower_{leg}"/>'
                      f'<child link="toe_{leg}"/><origin xyz="{nums(*lg.toe)}" rpy="0 0 0"/></joint>\n')
    materials = ('  <material name="shell"><color rgba="0.75 0.75 0.72 1"/></material>\n'
                 '  <material name="leg"><color rgba="0.25 0.25 0.28 1"/></material>\n'
                 '  <material name="toe"><color rgba="0.9 0.45 0.1 1"/></material>\n')
    return (f'<?xml version="1.0"?>\n<!-- polypod: {board.name}, generated from its board file '
            f'(polypod urdf); the joints\' limits are the board\'s -->\n<robot name="polypod_{board.name}">\n'
            + materials + "".join(links) + "".join(js) + "</robot>\n")
