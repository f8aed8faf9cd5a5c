"""A new servo model of a known family is one row of the catalogue: in a temporary copy
of the package, one row for a made-up model (and one in the emulator's own table,
since the emulator stands in for the device and shares nothing with the catalogue),
then a board of it loads, the bus budget names it, the scan finds and names it, the
hardware backend configures it, and both simulators move it at its own speed."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = {"tools": "polypod", "boards": "polypod/boards", "hal": "polypod/hal", "sim_hal": "polypod/sim",
          "firmware": "polypod/firmware"}

CATALOGUE_ROW = '''
MODELS["xl430_w999"] = ServoModel(
    "xl430_w999", "XL430-W999 (made up)", 1999, items=_x_table(drive_mode_max=13, **_XL430_TABLE),
    speed_deg_s=500.0, stall_torque_nm=1.1, rated_v=12.0, operating_modes=_frozen(X_OPERATING_MODES),
    defaults=_x_defaults(**_XL430_DEFAULTS), **_X)
MODEL_BY_NUMBER[1999] = "xl430_w999"
'''
EMULATOR_ROW = '''
SPECS["xl430_w999"] = ServoSpec(XL, 1999, _X_TPD, 500.0, 12.0)
'''

SCRIPT = r'''
import math
from polypod import boards
from polypod.boards.servos import MODELS
from polypod.emulators import emulator_board
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.hal.budget import budget_table
from polypod.hal.dynamixel_port import open_port
from polypod.hal.dynamixel_scan import combos, find, product
from polypod.hal.robot import HardwareHal
from polypod.sim.kinematic import KinematicSim
from polypod.sim.physics_params import PhysicsParams

# the emulator's generous reply allowance fits the bus budget at a slow loop
swap = lambda text: text.replace('model = "2xl430"', 'model = "xl430_w999"').replace("rate_hz = 100.0", "rate_hz = 10.0")
board = boards.load_board(str(OUT / "made_up.toml"))
assert {j.model for j in board.joints if j.role.startswith("body")} == {"xl430_w999"}
print("budget:", [line for line in budget_table(board).splitlines() if "XL430-W999" in line][0].strip())
sim = KinematicSim(board)
k = board.joint_names.index("body_yaw_1")
print("kinematic speed deg/s:", round(math.degrees(sim._speed_rad_s[k]), 6))
print("physics servo:", PhysicsParams.servo("xl430_w999"))
import logging
from polypod.firmware.runtime import Firmware
from polypod.sim.physics import PhysicsSim
quiet = logging.getLogger("quiet")
quiet.setLevel(logging.CRITICAL)
short = boards.load_board(str(OUT / "made_up.toml"), ["gait.period_s=1", "loop.ramp_s=0.2", "loop.stop_ramp_s=0.2"])
for hal in (KinematicSim(short), PhysicsSim(short)):        # both simulators walk it, a cycle each
    res = Firmware(short, hal, log=quiet).run(1)
    print(type(hal).__name__ + ":", res.exit_code, res.completed)
with DynamixelEmulator(servos_for_board(board)) as emu:
    port = open_port(emu.path, 1_000_000, 5.0)
    try:
        found, _ = find(port, combos([1_000_000], (2,)), [11, 12, 13], 5.0, timeout_ms=30)
    finally:
        port.close()
    print("scan:", sorted((f.id, product(f.model_number)) for f in found))
    hw = HardwareHal(emulator_board(OUT, emu.path, base="centipede8", edit=swap))
    hw.joints.configure()                  # the servos' part: the emulator has no toe sensors
    try:
        print("configured:", emu.servo(11).table[11], emu.servo(11).table[64])   # position mode, torque off
    finally:
        hw.joints.close()
'''


@pytest.mark.slow
def test_a_made_up_model_of_a_known_family_is_one_row(tmp_path):
    pkg = tmp_path / "site"
    for src, dst in LAYOUT.items():
        shutil.copytree(ROOT / src, pkg / dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "test.sh"))
    with open(pkg / "polypod/boards/servos.py", "a") as f:
        f.write(CATALOGUE_ROW)
    with open(pkg / "polypod/emulators/dynamixel_emulator.py", "a") as f:
        f.write(EMULATOR_ROW)
    out = tmp_path / "out"
    out.mkdir()
    board = (ROOT / "boards" / "centipede8.toml").read_text().replace('model = "2xl430"', 'model = "xl430_w999"')
    (out / "made_up.toml").write_text(board)
    env = {**os.environ, "PYTHONPATH": str(pkg)}
    code = f"from pathlib import Path\nOUT = Path({str(out)!r})\n" + SCRIPT
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    lines = dict(line.split(": ", 1) for line in done.stdout.splitlines())
    assert "XL430-W999 (made up)" in lines["budget"]
    assert lines["kinematic speed deg/s"] == "500.0"                            # its own row's speed
    tau, w0 = (float(v) for v in lines["physics servo"].strip("()").split(","))
    assert tau == 1.1 and w0 == pytest.approx(500.0 * 3.141592653589793 / 180, rel=1e-12)
    # IDs 11 and 12 are module 1's body joints; 13, its AX-12A shoulder, speaks 1.0 only
    assert lines["scan"] == "[(11, 'XL430-W999 (made up) (model 1999)'), (12, 'XL430-W999 (made up) (model 1999)')]"
    assert lines["configured"] == "3 0"
    assert lines["KinematicSim"] == "0 1" and lines["PhysicsSim"] == "0 1"


def test_the_copy_is_what_python_imports(tmp_path):
    """The test above runs the copy, not the installed package: PYTHONPATH comes first."""
    pkg = tmp_path / "site" / "polypod"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("WHERE = 'the copy'\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    done = subprocess.run([sys.executable, "-c", "import polypod; print(polypod.WHERE)"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "the copy", done.stderr
