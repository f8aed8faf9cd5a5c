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
# The walks are on the wall clock. The agreement walks the board as it is (short ramps,
# an abrupt start, made both sides' trials chaotic: speed spreads of 0.15-0.19 BLC); the
# joints' test on flat ground walks short ramps and the gait at twice the paper's frequency
FAST = (("ramp_s = 2.0", "ramp_s = 0.5"), ("stop_ramp_s = 1.0", "stop_ramp_s = 0.5"), ("period_s = 6.0", "period_s = 3.0"))
SWEEP = ["experiment", "av-sweep", "--only", f"terrain={TERRAIN}", "--only", "a_v_deg=20,30",
         "--trials", str(TRIALS), "--cycles", str(CYCLES), "--seed", str(SEED), "--json"]
# Agreement: the hardware path's mean within this many of the larger of the two sides'
# spreads (trial to trial standard deviation), or FLOOR_* if larger. The terrain makes
# trials chaotic (two runs of the same hardware sweep differed by 0.08 BLC), and the
# robot's displacement (the track, start to end) includes its start and stop ramps where
# the simulator's is the cycles' own: the joints' test below is the sharp one.
SPREADS = 3.0
FLOOR_BLC, FLOOR_GAMMA = 0.05, 0.05


@pytest.fixture(scope="module")
def virtual(tmp_path_factory):
    """`polypod emulate --physics` on the sweep's terrain (`--prompts auto` places it on each
    trial's seed), horns off centre and calibrated."""
    d, cli_env = tmp_path_factory.mktemp("physics-robot"), dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--physics", "--terrain", TERRAIN,
                             "--seed", str(SEED), "--horn-offsets-deg", "10",
                             "--dir", str(d)], env=cli_env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 60
    for line in proc.stdout:
        if line.startswith("Ctrl-C") or time.monotonic() > t_end:
            break
    assert proc.poll() is None, proc.stderr.read()
    yield fast_board(d, ()), cli_env
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    print(err)
    assert proc.returncode == 0 and "cannot keep up" not in err, err


def fast_board(d, changes=FAST):
    """The emulator's copy of the board with these changes, beside it (its calibration too)."""
    text = (d / "centipede12.toml").read_text()
    for old, new in changes:
        assert old in text, old
        text = text.replace(old, new)
    (d / "fast.toml").write_text(text)
    (d / "fast.calibration.toml").write_text((d / "centipede12.calibration.toml").read_text())
    return d


def polypod(args, env, code: str = "", timeout: float = 600) -> subprocess.CompletedProcess:
    """polypod ARGS in its own process; `code` runs first (a planted mistake)."""
    run = code + "\nimport sys\nfrom polypod.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    return subprocess.run([sys.executable, "-c", run, *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def hardware_sweep(d, env, *extra, code: str = "", board: str | None = None):
    done = polypod([*SWEEP, *extra, "--hardware", "--board", board or str(d / "fast.toml"),
                    "--tracking", str(d / "tracking.csv"), "--prompts", "auto"], env, code)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)["rows"], done.stderr




def tolerance(sim_row, hw_row, key, floor):
    return max(floor, SPREADS * max(sim_row[f"{key}_std"], hw_row.get(f"{key}_std") or 0.0))


def agrees(sim_row, hw_row) -> bool:
    return (abs(hw_row["speed_blc_mean"] - sim_row["speed_blc_mean"]) <= tolerance(sim_row, hw_row, "speed_blc", FLOOR_BLC)
            and abs(hw_row["gamma_mean"] - sim_row["gamma_mean"]) <= tolerance(sim_row, hw_row, "gamma", FLOOR_GAMMA))


def test_the_hardware_path_walks_as_the_simulator_on_the_same_terrains(virtual):
    d, env = virtual
    done = polypod([*SWEEP, "--sim", "physics", "--board", str(d / "fast.toml"), "--workers", "2"], env)
    assert done.returncode == 0, done.stderr[-3000:]
    simulated = {r["a_v_deg"]: r for r in json.loads(done.stdout)["rows"]}
    rows, err = hardware_sweep(d, env)
    for hw in rows:
        sim = simulated[hw["a_v_deg"]]
        print(f"A_v {hw['a_v_deg']}: hardware path {hw['trials']} trials speed {hw['speed_blc_mean']:.3f} +- "
              f"{hw['speed_blc_std']:.3f} BLC, gamma {hw['gamma_mean']:.3f} +- {hw['gamma_std']:.3f}; simulator "
              f"speed {sim['speed_blc_mean']:.3f} +- {sim['speed_blc_std']:.3f}, gamma {sim['gamma_mean']:.3f} +- "
              f"{sim['gamma_std']:.3f}")
        assert hw["trials"] == TRIALS, err[-3000:]
        assert agrees(sim, hw), (hw, sim)


# ---------------------------------------------------------------- the joints, at the ground truth
# On flat ground, each joint's true angle in the physics robot (its emulator's joints file)
# against the same joint in the physics simulator walking the same board (no hardware
# path at all): both start their clocks at torque on, so the two are aligned in time.
JOINT_RMS_DEG = 5.0           # the hardware path's own (servo timing, 50 Hz bus) stayed within 3.1; a mistake shows 8 or more
JOINT_CYCLES = 1


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    d, env = tmp_path_factory.mktemp("physics-flat"), dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--physics", "--terrain", "flat",
                             "--horn-offsets-deg", "10", "--seed", "4", "--dir", str(d)], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("Ctrl-C"):
            break
    assert proc.poll() is None, proc.stderr.read()
    yield fast_board(d), env
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=30)


def read_joints(path):
    import csv
    with open(path) as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    return {k[:-4]: [float(r[k]) for r in rows] for k in rows[0] if k.endswith("_deg")}, \
        [float(r["time_s"]) for r in rows]


def simulated_joints(board_path, cycles=JOINT_CYCLES, controller="open:30"):
    """Each joint's true angle (degrees) at every tick of the physics simulator walking the board."""
    import numpy as np
    from polypod import boards
    from polypod.backends import build_hal
    from polypod.firmware.controllers import make_controller
    from polypod.firmware.runtime import Firmware
    import logging
    board = boards.load_board(str(board_path))
    hal = build_hal(board, "physics", terrain="flat", seed=4)
    samples = []
    advance = hal._advance

    def sampled(t_from, t_to):
        advance(t_from, t_to)
        samples.append((t_to, np.degrees(hal.data.qpos[hal._joint_qadr])))
    hal._advance = sampled
    hal.clock._advance = sampled
    log = logging.getLogger("test.sim")
    log.setLevel(logging.ERROR)
    res = Firmware(board, hal, make_controller(board, controller), log=log).run(cycles)
    assert res.exit_code == 0, res.stop_reason
    t = [s[0] for s in samples]
    return {j.name: [s[1][k] for s in samples] for k, j in enumerate(board.joints)}, t


_SIMULATED = {}


def _simulated(board_path):
    """The simulator's walk, once for every comparison with it."""
    if board_path not in _SIMULATED:
        _SIMULATED[board_path] = simulated_joints(board_path)
    return _SIMULATED[board_path]


def joint_misses(d, env, code="", board=None, extra=()) -> tuple[dict, str]:
    """RMS (deg) of each joint's true angle walking `run --hardware` against the simulator's."""
    import numpy as np
    track = d / "tracking.joints.csv"
    before = track.stat().st_mtime if track.exists() else 0.0
    done = polypod(["run", "--hardware", "--board", board or str(d / "fast.toml"), "--cycles",
                    str(JOINT_CYCLES), "--controller", "open:30", *extra], env, code)
    t_end = time.monotonic() + 10
    while (not track.exists() or track.stat().st_mtime == before) and time.monotonic() < t_end:
        time.sleep(0.1)
    if done.returncode != 0:
        return {}, done.stdout + done.stderr
    hw, t_hw = read_joints(track)
    sim, t_sim = _simulated(str(d / "fast.toml"))
    span = min(t_hw[-1], t_sim[-1])
    grid = np.arange(0.5, span - 0.5, 0.02)
    return {name: float(np.sqrt(np.mean((np.interp(grid, t_hw, hw[name]) - np.interp(grid, t_sim, sim[name])) ** 2)))
            for name in hw}, done.stderr


def test_the_gait_reaches_every_joint_as_in_the_simulator(flat, tmp_path):
    d, env = flat
    tel, rec = tmp_path / "walk.jsonl", tmp_path / "walk.mcap"
    misses, err = joint_misses(d, env, extra=["--mocap", str(d / "pose"), "--telemetry", str(tel),
                                              "--record", str(rec)])
    assert misses, err[-2000:]
    # the virtual motion capture in the loop: the cycle's displacement, and world -> head
    from polypod.firmware.telemetry import read_telemetry
    from test_record import read_back
    (cycle,) = read_telemetry(str(tel))[1]
    assert cycle["displacement_bl"] > 0.3, cycle            # about 0.6 BL a cycle on flat ground
    tf = [m.transforms[0].transform.translation for _, m in read_back(rec)[2]["/tf"]]
    assert tf[-1].x - tf[0].x > 0.2 and all(0.02 < t.z < 0.2 for t in tf)
    worst = max(misses, key=misses.get)
    print(f"joints, hardware path vs simulator, RMS: worst {worst} {misses[worst]:.2f} deg, median "
          f"{sorted(misses.values())[len(misses) // 2]:.2f} deg")
    assert misses[worst] < JOINT_RMS_DEG, misses


PLANTED = {
    # the board's direction of one joint the wrong way round (a board file slip)
    "orientation flipped": dict(board_edit=("[joints.leg_lift_3]", "orientation = 1", "orientation = -1")),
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
def test_a_mistake_planted_in_the_hardware_path_is_seen(flat, mistake, tmp_path):
    d, env = flat
    plant = PLANTED[mistake]
    board = None
    if "board_edit" in plant:
        section, old, new = plant["board_edit"]
        text = (d / "fast.toml").read_text()
        end = text.index(old, text.index(section))
        board = tmp_path / "fast.toml"
        board.write_text(text[:end] + new + text[end + len(old):])
        (tmp_path / "fast.calibration.toml").write_text((d / "fast.calibration.toml").read_text())
        board = str(board)
    misses, err = joint_misses(d, env, plant.get("code", ""), board)
    if not misses:                       # it did not walk: it must have stopped safely, saying why
        assert "safe stop" in err and "torque off" in err and "Traceback" not in err, err[-2000:]
        print(f"{mistake}: stopped safely: {[l for l in err.splitlines() if 'safe stop' in l][0]}")
        return
    worst = max(misses, key=misses.get)
    print(f"{mistake}: worst joint {worst}, {misses[worst]:.1f} deg RMS from the simulator's")
    assert misses[worst] > JOINT_RMS_DEG, misses
