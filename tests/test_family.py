"""Robots of the family on the virtual robot of `polypod emulate`: the XL330 board (every
joint an XL330-M288, one servo family) and the FSR board (force-sensing resistors
through ADS1115 ADCs), each walked through a lab's first day: scan, setup, zero,
contacts, range, doctor, a servo's whole control table, a walk on the hardware path."""
import math
import sys
import time

import pytest

from polypod import boards
from polypod.cli import main
from polypod.emulators.robot import VirtualRobot

TPD = 4096 / 360                 # X series ticks per degree (e-manual), written here independently
SHORT = ["--set", "gait.period_s=1", "--set", "loop.ramp_s=0.2", "--set", "loop.stop_ramp_s=0.2"]


class Keyboard:
    """stdin as the operator types it; before[k] runs before the k-th Enter."""

    def __init__(self, before=None):
        self.before, self.asked = before or {}, 0

    def readline(self):
        k, self.asked = self.asked, self.asked + 1
        self.before.get(k, lambda: None)()
        return "\n"


@pytest.fixture(params=["centipede12_xl330", "centipede12_fsr"])
def robot(request, tmp_path):
    mine = tmp_path / "mine" / f"{request.param}.toml"
    mine.parent.mkdir()
    mine.write_text(boards.BOARDS_DIR.joinpath(f"{request.param}.toml").read_text())
    with VirtualRobot(boards.load_board(str(mine)), tmp_path / "emu") as r:
        yield r


def run(argv, capsys, stdin=None, monkeypatch=None):
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", stdin)
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
def test_a_labs_first_day_on_the_virtual_robot(robot, capsys, monkeypatch, cli_env):
    board, path, port = robot.board, str(robot.board_path), robot.port
    baud = board.buses[0].baud
    product = {"centipede12_xl330": "XL330-M288-T", "centipede12_fsr": "AX-12A"}[board.name]

    code, out, err = run(["calibrate", "scan", "--port", port, "--baud", str(baud), "--timeout-ms", "20"], capsys)
    assert code == 0, err
    assert out.count(product) == (24 if board.name.endswith("xl330") else 12), out

    code, out, err = run(["calibrate", "setup", "--board", path, "--yes"], capsys)
    assert code == 0 and "24 servos set up" in out, out + err

    code, out, err = run(["calibrate", "zero", "--board", path], capsys, Keyboard(), monkeypatch)
    assert code == 0, out + err
    offsets = boards.load_board(path)
    assert all(j.offset_rad == 0.0 for j in offsets.joints)        # every horn at its centre

    def hold(up):
        robot.held = up
    kb = Keyboard({0: lambda: hold(True), 1: lambda: hold(False)})
    code, out, err = run(["calibrate", "contacts", "--board", path], capsys, kb, monkeypatch)
    assert code == 0, out + err
    got = boards.load_board(path)
    sensor = got.sensors.model
    if sensor.contact_below:        # MPR121: lifted ~220, standing ~3: a quarter of the way up, ~57
        assert all(50 <= leg.threshold_counts <= 64 for leg in got.legs)
    else:                           # FSR: lifted ~40, standing ~18000: a quarter of the way down, ~13510
        assert all(13300 <= leg.threshold_counts <= 13700 for leg in got.legs), [leg.threshold_counts for leg in got.legs]

    emu = robot.emulator
    lift = got.joint("leg_lift_1")
    servo = emu.servo(lift.id, 1 if lift.model == "ax12a" else 2)
    tpd = 1023 / 300 if lift.model == "ax12a" else TPD
    centre = 512 if lift.model == "ax12a" else 2048

    class Sweep(Keyboard):
        def readline(self):
            if self.asked == 0:
                for deg in (-70.0, 72.0, 0.0):              # both ends, then back through neutral
                    with emu.lock:
                        servo.present_ticks = round(centre + deg * tpd)
                        mark = len(emu.log)
                    deadline = time.monotonic() + 30
                    while sum(1 for _, _, kind, i in emu.log[mark:] if kind == "read" and i == lift.id) < 2:
                        assert time.monotonic() < deadline
                        time.sleep(0.01)
            return super().readline()
    code, out, err = run(["calibrate", "range", "--board", path, "--joint", "leg_lift_1", "--margin-deg", "2"],
                         capsys, Sweep(), monkeypatch)
    assert code == 0, out + err
    j = boards.load_board(path).joint("leg_lift_1")
    assert math.degrees(j.min_rad) == pytest.approx(-68.0, abs=0.15) and math.degrees(j.max_rad) == pytest.approx(
        70.0, abs=0.15)

    code, out, err = run(["doctor", "--board", path], capsys)
    assert code == 0 and "doctor: ready to walk" in out, out + err
    assert out.count(f"{sensor.name.upper()} ") >= len(got.sensors.chips)

    code, out, err = run(["servo", "dump", "--board", path, "--id", str(got.joint("body_yaw_1").id)], capsys)
    assert code == 0, err
    if board.name.endswith("xl330"):
        assert "present_current" in out and "backup_ready" in out and "XL330-M288-T" in out

    # the walk in a process of its own, as on the robot: in this one its loop would share
    # the interpreter with the virtual robot's threads, which a busy machine turns into
    # missed periods that no robot has
    import subprocess
    walk = subprocess.run([sys.executable, "-m", "polypod", "run", "--hardware", "--board", path, "--cycles", "1",
                           *SHORT], env=cli_env, capture_output=True, text=True, timeout=120)
    assert walk.returncode == 0 and "stop: completed" in walk.stdout + walk.stderr, walk.stdout + walk.stderr
