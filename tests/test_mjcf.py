"""`polypod mjcf`: the physics simulator's model as a file MuJoCo loads, with the
terrain patch fixed where the simulator laid it."""
import subprocess
import sys

import pytest

import numpy as np

pytestmark = pytest.mark.slow   # the fast subset (-m "not slow") leaves this module out


def test_mjcf_file_loads_with_the_terrain_patch(tmp_path, cli_env, board12):
    import mujoco

    from polypod.sim.terrain import make_terrain
    out = tmp_path / "c12.xml"
    res = subprocess.run([sys.executable, "-m", "polypod", "mjcf", "--terrain", "rugose:0.32", "--seed", "4",
                          "--out", str(out)], capture_output=True, text=True, env=cli_env)
    assert res.returncode == 0, res.stderr
    assert f"python -m mujoco.viewer --mjcf {out}" in res.stdout
    m = mujoco.MjModel.from_xml_path(str(out))
    d = mujoco.MjData(m)
    assert m.nu == len(board12.joints) and m.nkey == 1 and (m.body_mocapid == -1).all()
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
    blocks = [g for g, n in enumerate(names) if n.startswith("blk_")]
    assert len(blocks) > 100
    terrain = make_terrain("rugose:0.32", seed=4)
    tops = d.geom_xpos[blocks, 2] + m.geom_size[blocks, 2]
    want = [terrain.height_m(x, y) for x, y in d.geom_xpos[blocks, :2]]
    assert np.allclose(tops, want, atol=1e-6)        # MJCF text keeps ~7 digits
    assert np.ptp(tops) > 0.02                                  # a rugged patch, not a plane
    # the keyframe is the simulator's settled pose: the head stands above the blocks under it
    under = [t for t, (x, y) in zip(tops, d.geom_xpos[blocks, :2]) if abs(x - d.qpos[0]) < 0.1 and abs(y) < 0.1]
    assert d.qpos[2] > max(under)
