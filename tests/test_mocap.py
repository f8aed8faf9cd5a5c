"""The motion-capture feed (`run --hardware --mocap FILE`): a line of the head's pose,
read at most every 20 ms, no pose when it is stale, missing or not a pose, said once."""
import math

import pytest

from polypod.cli import main
from polypod.hal.mocap import READ_PERIOD_S, STALE_S, PoseFeed, parse_pose


@pytest.mark.parametrize("line, want", [
    ("100.5 1 2 0.1 1 0 0 0\n", (100.5, (1.0, 2.0, 0.1, 1.0, 0.0, 0.0, 0.0))),
    # a quaternion a little off unit length is normalised: (0, 0, 0, 1.02) -> (0, 0, 0, 1)
    ("7 0 0 0 0 0 0 1.02", (7.0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))),
])
def test_a_pose_line_is_read(line, want):
    t, pose = parse_pose(line)
    assert t == want[0] and pose == pytest.approx(want[1])


@pytest.mark.parametrize("line", ["", "1 2 3", "1 2 3 4 5 6 7 8 9", "1 2 3 nan 1 0 0 0", "1 2 3 4 x 0 0 0",
                                  "1 2 3 4 2 0 0 0", "1 2 3 4 0 0 0 0"])
def test_what_is_not_a_pose_line_is_none(line):
    assert parse_pose(line) is None


class Clocks:
    def __init__(self):
        self.wall, self.mono = 1000.0, 50.0


def test_the_feed_is_read_at_most_every_period_and_goes_stale(tmp_path):
    path, c, said = tmp_path / "pose", Clocks(), []
    feed = PoseFeed(str(path), said.append, wall=lambda: c.wall, clock=lambda: c.mono)
    assert feed.pose() is None and len(said) == 1 and "no fresh pose" in said[0]     # no file yet: said once
    assert feed.pose() is None and len(said) == 1
    path.write_text("1000.0 0.5 0 0.08 1 0 0 0\n")
    assert feed.pose() is None                     # read less than READ_PERIOD_S ago: not read again yet
    c.mono += READ_PERIOD_S
    assert feed.pose() == (0.5, 0.0, 0.08, 1.0, 0.0, 0.0, 0.0) and said[-1].endswith("again")
    path.write_text("1000.0 0.7 0 0.08 1 0 0 0\n")
    c.mono += READ_PERIOD_S / 2
    assert feed.pose()[0] == 0.5                   # the same pose until the next read
    c.wall += STALE_S + 0.01                       # the tracker stopped writing
    c.mono += READ_PERIOD_S
    assert feed.pose() is None and len(said) == 3


def test_mocap_is_an_option_of_the_robot(capsys):
    assert main(["run", "--mocap", "pose"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("polypod: error: --mocap is the robot's motion capture") and err.count("\n") == 1


def test_the_physics_robot_writes_the_feed_the_robot_reads(tmp_path):
    pytest.importorskip("mujoco")
    from polypod import boards
    from polypod.emulators.physics_robot import PhysicsRobot
    r = PhysicsRobot(boards.load_board("centipede12"), tmp_path)
    try:
        r.step(0.002)
        feed = PoseFeed(str(r.pose_file))
        x, y, z, qw, qx, qy, qz = feed.pose()
        assert (x, y) == pytest.approx(r.world.head_pose()[:2], abs=1e-4)
        assert 0.02 < z < 0.2 and math.isclose(qw * qw + qx * qx + qy * qy + qz * qz, 1.0, abs_tol=1e-3)
    finally:
        r.emulator.__exit__(None, None, None)
