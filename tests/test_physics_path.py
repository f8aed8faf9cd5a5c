"""The robot path end to end against a body and a ground: `experiment av-sweep
--hardware` walked on `polypod emulate --physics` (real processes: the firmware, its
drivers and the protocol over a pseudo-terminal, the toe chips over the I2C stand-in,
calibrated horn offsets, the wall clock) gives the speed and gamma that `experiment
av-sweep --sim physics` gives on the same terrains; a mistake planted in the hardware
path breaks that agreement or stops the robot safely."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("mujoco")

pytestmark = pytest.mark.slow

TERRAIN, SEED, TRIALS, CYCLES = "rugose:0.17", 1, 2, 2
SWEEP = ["experiment", "av-sweep", "--only", f"terrain={TERRAIN}", "--only", "a_v_deg=20,30",
         "--trials", str(TRIALS), "--cycles", str(CYCLES), "--seed", str(SEED), "--json"]
# Agreement: the hardware path's mean within this many of the larger of the two
# spreads (trial to trial standard deviation) of the simulator's, or FLOOR_* if larger
SPREADS = 2.0
FLOOR_BLC, FLOOR_GAMMA = 0.05, 0.05


@pytest.fixture(scope="module")
def virtual(tmp_path_factory, cli_env):
    """`polypod emulate --physics` on the sweep's terrains (the placement after each walk
    steps through seeds SEED, SEED + 1 as the sweep's trials do), horns off centre and
    calibrated."""
    d = tmp_path_factory.mktemp("physics-robot")
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--physics", "--terrain", TERRAIN,
                             "--seed", str(SEED), "--terrain-seeds", str(TRIALS), "--horn-offsets-deg", "10",
                             "--dir", str(d)], env=cli_env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 60
    for line in proc.stdout:
        if line.startswith("Ctrl-C") or time.monotonic() > t_end:
            break
    assert proc.poll() is None, proc.stderr.read()
    yield d, cli_env
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    print(err)
    assert proc.returncode == 0 and "cannot keep up" not in err, err


def polypod(args, env, code: str = "", timeout: float = 600) -> subprocess.CompletedProcess:
    """polypod ARGS in its own process; `code` runs first (a planted mistake)."""
    run = code + "\nimport sys\nfrom polypod.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    return subprocess.run([sys.executable, "-c", run, *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def hardware_sweep(d, env, *extra, code: str = "", board: str | None = None):
    done = polypod([*SWEEP, *extra, "--hardware", "--board", board or str(d / "centipede12.toml"),
                    "--tracking", str(d / "tracking.csv"), "--prompts", "auto"], env, code)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)["rows"], done.stderr


@pytest.fixture(scope="module")
def simulated(virtual):
    d, env = virtual
    done = polypod([*SWEEP, "--sim", "physics", "--board", str(d / "centipede12.toml"), "--workers", "1"], env)
    assert done.returncode == 0, done.stderr[-3000:]
    return {r["a_v_deg"]: r for r in json.loads(done.stdout)["rows"]}


def tolerance(sim_row, hw_row, key, floor):
    return max(floor, SPREADS * max(sim_row[f"{key}_std"], hw_row.get(f"{key}_std") or 0.0))


def agrees(sim_row, hw_row) -> bool:
    return (abs(hw_row["speed_blc_mean"] - sim_row["speed_blc_mean"]) <= tolerance(sim_row, hw_row, "speed_blc", FLOOR_BLC)
            and abs(hw_row["gamma_mean"] - sim_row["gamma_mean"]) <= tolerance(sim_row, hw_row, "gamma", FLOOR_GAMMA))


def test_the_hardware_path_walks_as_the_simulator_on_the_same_terrains(virtual, simulated):
    d, env = virtual
    rows, err = hardware_sweep(d, env)
    for hw in rows:
        sim = simulated[hw["a_v_deg"]]
        print(f"A_v {hw['a_v_deg']}: hardware path {hw['trials']} trials speed {hw['speed_blc_mean']:.3f} +- "
              f"{hw['speed_blc_std']:.3f} BLC, gamma {hw['gamma_mean']:.3f} +- {hw['gamma_std']:.3f}; simulator "
              f"speed {sim['speed_blc_mean']:.3f} +- {sim['speed_blc_std']:.3f}, gamma {sim['gamma_mean']:.3f} +- "
              f"{sim['gamma_std']:.3f}")
        assert hw["trials"] == TRIALS, err[-3000:]
        assert agrees(sim, hw), (hw, sim)


PLANTED = {
    # the board's direction of one body joint the wrong way round (a board file slip)
    "orientation flipped": dict(board_edit=("name = \"body_yaw_3\"", "orientation = 1", "orientation = -1")),
    # the calibrated horn offsets dropped on the way to the drivers
    "calibration offset ignored": dict(code=(
        "import dataclasses\nimport polypod.backends as b\n_build = b.build_hal\n"
        "def build_hal(board, kind, **kw):\n"
        "    if kind == 'hardware':\n"
        "        board = dataclasses.replace(board, joints=tuple(dataclasses.replace(j, offset_rad=0.0) "
        "for j in board.joints))\n"
        "    return _build(board, kind, **kw)\n"
        "b.build_hal = build_hal\n")),
    # the AX-12A's ticks a degree taken for the X series' (4096 a turn instead of 1024 over 300 deg)
    "ticks per degree wrong": dict(code=(
        "import dataclasses\nfrom polypod.boards import servos\n"
        "servos.MODELS['ax12a'] = dataclasses.replace(servos.MODELS['ax12a'], ticks_per_deg=4096 / 360)\n")),
}


@pytest.mark.parametrize("mistake", list(PLANTED))
def test_a_mistake_planted_in_the_hardware_path_is_seen(virtual, simulated, mistake, tmp_path):
    d, env = virtual
    plant = PLANTED[mistake]
    board = None
    if "board_edit" in plant:
        joint, old, new = plant["board_edit"]
        text = (d / "centipede12.toml").read_text()
        at = text.index(joint)
        end = text.index(old, at)
        board = tmp_path / "centipede12.toml"
        board.write_text(text[:end] + new + text[end + len(old):])
        (tmp_path / "centipede12.calibration.toml").write_text((d / "centipede12.calibration.toml").read_text())
        board = str(board)
    rows, err = hardware_sweep(d, env, "--only", "a_v_deg=30", code=plant.get("code", ""), board=board)
    (hw,) = rows
    sim = simulated[30]
    stopped = hw["trials"] == 0 and "safe stop" in err and "torque off" in err
    print(f"{mistake}: {hw['trials']} trials, speed {hw['speed_blc_mean']}, gamma {hw['gamma_mean']} "
          f"(simulator {sim['speed_blc_mean']:.3f}, {sim['gamma_mean']:.3f})")
    assert stopped or (hw["trials"] and not agrees(sim, {**hw, "speed_blc_std": 0.0, "gamma_std": 0.0})), err[-2000:]
