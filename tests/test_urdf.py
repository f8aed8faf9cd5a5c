"""`polypod urdf`: the robot of a board as URDF, read back by a URDF parser (yourdfpy)
and by MuJoCo, against the board's values and figures computed by hand."""
import math

import numpy as np
import pytest

from polypod import boards
from polypod.cli import main

AXES = {"body_yaw": (0, 0, 1), "body_pitch": (0, -1, 0), "leg_lift": (1, 0, 0), "leg_yaw": (0, 0, -1)}


def export(tmp_path, board, capsys):
    out = tmp_path / f"{board}.urdf"
    assert main(["urdf", "--board", board, "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {out}: {board}, ")
    return out


@pytest.mark.slow        # yourdfpy's import (trimesh) alone takes a second
@pytest.mark.parametrize("name, modules, total_kg", [("centipede12", 6, 6 * (0.30 + 2 * 0.02)),
                                                     ("centipede8", 4, 4 * (0.30 + 2 * 0.02))])
def test_the_urdf_has_the_boards_links_joints_limits_axes_and_masses(tmp_path, capsys, name, modules, total_kg):
    import yourdfpy
    board = boards.load_board(name)
    robot = yourdfpy.URDF.load(str(export(tmp_path, name, capsys)), load_meshes=False)
    assert robot.validate()
    # per module: a yaw stage, the shell, the drum, the shoulder bar, 2 x 2 leg links and 2 toe
    # frames; the head
    assert len(robot.robot.links) == 10 * modules + 1 and robot.base_link == "head"
    passive = {f"{kind}_{side}{i}" for kind in ("lift", "knee") for side in "LR" for i in range(1, modules + 1)}
    toes = {f"toe_{side}{i}" for side in "LR" for i in range(1, modules + 1)}
    assert set(robot.joint_map) == set(board.joint_names) | passive | toes and len(robot.joint_map) == 10 * modules
    assert {robot.joint_map[t].type for t in toes} == {"fixed"}
    for j in board.joints:
        got = robot.joint_map[j.name]
        assert got.type == "revolute" and tuple(got.axis) == AXES[j.role], j.name
        assert (got.limit.lower, got.limit.upper) == pytest.approx((j.min_rad, j.max_rad), abs=1e-9), j.name
        assert got.limit.effort == (1.5 if j.model == "ax12a" else 1.4)       # stall torque, N m
    # the shipped boards' limits (degrees): yaw 60, pitch 55, shoulder 45, lift 75 either way
    assert robot.joint_map["body_pitch_2"].limit.upper == pytest.approx(math.radians(55))
    assert robot.joint_map["leg_lift_1"].limit.lower == pytest.approx(math.radians(-75))
    for side, sign in (("L", 1), ("R", -1)):
        lift = robot.joint_map[f"lift_{side}1"]
        assert tuple(lift.axis) == (sign, 0, 0) and lift.limit.effort == 0        # passive: a pivot, no motor
        assert (lift.limit.lower, lift.limit.upper) == pytest.approx((0, math.radians(60)))   # on its stop .. 60 deg
    assert sum(link.inertial.mass for link in robot.robot.links if link.inertial) == pytest.approx(total_kg, abs=1e-9)


@pytest.mark.slow        # yourdfpy, as above
def test_the_urdf_frames_and_signs_by_hand(tmp_path, capsys):
    import yourdfpy
    robot = yourdfpy.URDF.load(str(export(tmp_path, "centipede12", capsys)), load_meshes=False)

    def where(link, **angles):
        robot.update_cfg({n: angles.get(n, 0.0) for n in robot.actuated_joint_names})
        return robot.get_transform(link, "head")[:3, 3]
    # neutral: the left leg of module 1 on its stop. Its pivot sits d_l = 0.06 m behind joint 1 and
    # w = 0.06 m to the left; the leg (0.09 m) reaches h_l = 0.02 m below the stance toe, which is
    # 0.09 sin(35 deg) = 0.0516219 below the pivot: the toe 0.0716219 m down and
    # sqrt(0.09^2 - 0.0716219^2) = 0.0545007 m out, the knee half way (two 0.045 m links).
    assert where("lower_L1") == pytest.approx([-0.06, 0.06 + 0.0545007 / 2, -0.0716219 / 2], abs=1e-6)
    toe = robot.link_map["lower_L1"].visuals[1].origin[:3, 3]          # the toe sphere, from the knee
    assert toe == pytest.approx([0, 0.0545007 / 2, -0.0716219 / 2], abs=1e-6)
    # the toe's frame (its electrode) at the sphere's centre: the whole leg's reach from the pivot
    assert where("toe_L1") == pytest.approx([-0.06, 0.06 + 0.0545007, -0.0716219], abs=1e-6)
    # body_pitch_1 +30 deg swings module 1's rear down: its leg pivot d_l sin 30 = 0.03 m lower
    assert where("assembly_1", body_pitch_1=math.radians(30)) == pytest.approx(
        [-0.06 * math.cos(math.radians(30)), 0, -0.03], abs=1e-9)
    # leg_yaw_1 +30 deg swings the left leg toward the head: its pivot w sin 30 = 0.03 m forward
    assert where("upper_L1", leg_yaw_1=math.radians(30)) == pytest.approx(
        [-0.06 + 0.03, 0.06 * math.cos(math.radians(30)), 0], abs=1e-9)
    # module 2 starts a segment (0.12 m) behind module 1
    assert where("module_2") == pytest.approx([-0.12, 0, 0], abs=1e-12)
    # the shoulder bar, a 0.03 kg box of half-sides 0.01, 0.06, 0.005 m: m (b^2 + c^2) / 3 ...
    bar = robot.link_map["assembly_1"].inertial
    assert np.diag(bar.inertia) == pytest.approx([3.625e-5, 1.25e-6, 3.7e-5], rel=1e-9)


def test_mujoco_loads_it_with_the_joints_ranges_and_the_bodies_of_the_physics_model(tmp_path, capsys):
    import mujoco

    from polypod.sim.mjcf import build_mjcf
    from polypod.sim.physics_params import DEFAULT
    board = boards.load_board("centipede12")
    m = mujoco.MjModel.from_xml_path(str(export(tmp_path, "centipede12", capsys)))
    assert m.njnt == 48 and m.nu == 0
    for j in board.joints:
        k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)
        assert m.jnt_limited[k] and m.jnt_range[k] == pytest.approx([j.min_rad, j.max_rad], abs=1e-9), j.name
    knee = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "knee_R4")
    assert m.jnt_range[knee] == pytest.approx([0, math.radians(100)])
    # body by body, the mass and principal inertia MuJoCo computes from the physics model's own geoms
    # (MuJoCo fixes the URDF's root, the head, to the world, and the URDF splits each module's 2XL430
    # into a yaw stage of 1 g and the shell)
    phys = mujoco.MjModel.from_xml_string(build_mjcf(board, DEFAULT))
    body = lambda model, name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    names = [f"{kind}_{i}" for kind in ("drum", "assembly") for i in range(1, 7)] + \
            [f"{kind}_{side}{i}" for kind in ("upper", "lower") for side in "LR" for i in range(1, 7)]
    for name in names:
        a, b = body(m, name), body(phys, name)
        assert m.body_mass[a] == pytest.approx(phys.body_mass[b], rel=1e-9), name
        assert np.sort(m.body_inertia[a]) == pytest.approx(np.sort(phys.body_inertia[b]), rel=1e-6), name
    for i in range(1, 7):
        shell, stage = m.body_mass[body(m, f"module_{i}")], m.body_mass[body(m, f"yaw_{i}")]
        assert stage == pytest.approx(0.001) and shell + stage == pytest.approx(phys.body_mass[body(phys, f"module_{i}")])
    # every shape where the physics model has it, along the same axis (URDF has cylinders for capsules),
    # all joints at 0, seen from module 1 (the physics model's head floats above the ground)
    d, dp = mujoco.MjData(m), mujoco.MjData(phys)
    mujoco.mj_forward(m, d)
    mujoco.mj_forward(phys, dp)
    for name in names + [f"module_{i}" for i in range(1, 7)]:
        ours = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body(m, name)]
        theirs = [g for g in range(phys.ngeom) if phys.geom_bodyid[g] == body(phys, name)]
        assert len(ours) == len(theirs), name
        for a, b in zip(ours, theirs):
            here = d.geom_xpos[a] - d.xpos[body(m, "module_1")]
            there = dp.geom_xpos[b] - dp.xpos[body(phys, "module_1")]
            assert here == pytest.approx(there, abs=1e-9), name
            assert abs(d.geom_xmat[a][2::3] @ dp.geom_xmat[b][2::3]) == pytest.approx(1.0), name   # z axes


def test_the_export_refuses_to_overwrite_the_board(tmp_path, capsys):
    mine = tmp_path / "mine.toml"
    assert main(["board", "copy", "centipede8", str(mine)]) == 0
    before = mine.read_bytes()
    assert main(["urdf", "--board", str(mine), "--out", str(mine)]) == 2
    assert "is the board file" in capsys.readouterr().err and mine.read_bytes() == before
