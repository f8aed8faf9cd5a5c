"""`polypod calibrate range` end to end against the virtual robot of `polypod emulate`:
torque off, the test turns the emulated servos' horns as a person would (to both ends,
while the tool watches), Enter; the board's joint limits become the range seen, less
the margin, and nothing else in the file changes."""
import argparse
import math
import sys
import time

import pytest

from polypod import boards
from polypod.cli import calibrate as calibrate_cmd
from polypod.cli import main
from polypod.emulators.robot import VirtualRobot

TPD = {"ax12a": 1023 / 300, "2xl430": 4096 / 360}     # ticks per degree (e-manual), written here independently
CENTRE = {"ax12a": 512, "2xl430": 2048}
# calibrate zero's results on this robot: body_yaw_1's horn sits 2 deg off, leg_yaw_2 is mounted
# the other way round (orientation -1 in the board)
CALIBRATION = "[offsets_deg]\n" + "\n".join(
    f"{role}_{i} = {2.0 if (role, i) == ('body_yaw', 1) else 0.0}"
    for i in range(1, 5) for role in ("body_yaw", "body_pitch", "leg_yaw", "leg_lift")) + \
    "\n[thresholds_counts]\nL1 = 61\n[meta]\nboard = \"centipede8\"\n"


@pytest.fixture
def robot(tmp_path):
    mine = tmp_path / "mine" / "c8.toml"
    mine.parent.mkdir()
    text = boards.BOARDS_DIR.joinpath("centipede8.toml").read_text()
    mine.write_text(text.replace("id = 23\norientation = 1", "id = 23\norientation = -1"))
    boards.calibration_path_for(mine).write_text(CALIBRATION)
    with VirtualRobot(boards.load_board(str(mine)), tmp_path / "emu") as r:
        yield r


def calibrate(argv):
    parser = argparse.ArgumentParser(prog="polypod")
    calibrate_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["calibrate", *argv])
    return args.func(args)


class Operator:
    """stdin as the operator answers: before the k-th Enter, `moves[k]` (a list of poses,
    {joint: servo ticks}) is done pose after pose, each held until the tool has read every
    servo it moved twice (so it has seen it); None at k: Ctrl-C there."""

    def __init__(self, robot, moves):
        self.robot, self.moves, self.asked = robot, moves, 0

    def readline(self):
        k, self.asked = self.asked, self.asked + 1
        if k >= len(self.moves):
            return ""
        if self.moves[k] is None:
            raise KeyboardInterrupt
        for pose in self.moves[k]:
            self.turn(pose)
        return "\n"

    def turn(self, pose):
        emu = self.robot.emulator
        ids = [self.robot.board.joint(name).id for name in pose]
        with emu.lock:                      # no read half before, half after the move
            for name, ticks in pose.items():
                j = self.robot.board.joint(name)
                emu.servo(j.id, 1 if j.model == "ax12a" else 2).present_ticks = ticks
            mark = len(emu.log)
        deadline = time.monotonic() + 60
        while not all(sum(1 for _, _, kind, i in emu.log[mark:] if kind == "read" and i == x) >= 2 for x in ids):
            assert time.monotonic() < deadline, f"the tool never read {pose}"
            time.sleep(0.01)


def ticks(board, name, joint_deg):
    """The servo reading at a joint angle: centre + orientation (joint + offset), in ticks."""
    j = board.joint(name)
    offset = 2.0 if name == "body_yaw_1" else 0.0
    return round(CENTRE[j.model] + j.orientation * (joint_deg + offset) * TPD[j.model])


def seen(board, name, t):
    """The joint angle a servo reading stands for (the inverse, by hand)."""
    j = board.joint(name)
    offset = 2.0 if name == "body_yaw_1" else 0.0
    return j.orientation * (t - CENTRE[j.model]) / TPD[j.model] - offset


def test_every_joint_at_once_becomes_its_range_less_the_margin(robot, monkeypatch, capsys):
    board = robot.board
    before = robot.board_path.read_text().splitlines()
    # each joint to a low end, then a high one, then back to neutral, as a person would sweep them
    low = {j.name: ticks(board, j.name, -40 - k) for k, j in enumerate(board.joints)}
    high = {j.name: ticks(board, j.name, 35 + k) for k, j in enumerate(board.joints)}
    low["body_yaw_1"], high["body_yaw_1"] = 2048 - 700, 2048 + 650
    low["leg_yaw_2"], high["leg_yaw_2"] = 512 + 150, 512 - 140         # orientation -1: + ticks is - angle
    centre = {j.name: ticks(board, j.name, 0) for j in board.joints}
    op = Operator(robot, [[low, high, centre]])
    monkeypatch.setattr(sys, "stdin", op)
    assert calibrate(["range", "--board", str(robot.board_path)]) == 0
    assert op.asked == 1 and not any(s.torque_on for s in robot.servos)
    out = capsys.readouterr().out
    got = boards.load_board(str(robot.board_path))
    # by hand: body_yaw_1 read -700 / 11.375 = -61.538 deg at the servo, -63.538 about neutral (its
    # 2 deg offset), +650 / 11.375 - 2 = +55.143; less the 2 deg margin, inward to 0.1 deg
    assert (math.degrees(got.joint("body_yaw_1").min_rad), math.degrees(got.joint("body_yaw_1").max_rad)) == \
        pytest.approx((-61.5, 53.1), abs=1e-9)
    # leg_yaw_2, mounted the other way: 512 + 150 is -150 / 3.41 = -43.988 deg, 512 - 140 is +41.056
    assert (math.degrees(got.joint("leg_yaw_2").min_rad), math.degrees(got.joint("leg_yaw_2").max_rad)) == \
        pytest.approx((-41.9, 39.0), abs=1e-9)
    for j in board.joints:
        lo, hi = seen(board, j.name, low[j.name]), seen(board, j.name, high[j.name])
        want = (math.ceil(round((lo + 2) * 10, 6)) / 10, math.floor(round((hi - 2) * 10, 6)) / 10)
        g = got.joint(j.name)
        assert (math.degrees(g.min_rad), math.degrees(g.max_rad)) == pytest.approx(want, abs=1e-9), j.name
    # the rows show what each replaces: the shipped values, -60.0 .. 60.0 for a body yaw
    row = next(line for line in out.splitlines() if line.startswith("body_yaw_1 "))
    assert row.split() == ["body_yaw_1", "-60.0", "..", "60.0", "-61.5", "..", "+53.1", "-63.5", "..", "+55.1"]
    assert "note: body_yaw_2 is now" not in out and "polypod calibrate setup --board" in out
    # only min_deg and max_deg lines changed, each joint's two; every comment and other line kept
    after = robot.board_path.read_text().splitlines()
    assert len(after) == len(before)
    changed = [(a, b) for a, b in zip(before, after) if a != b]
    assert len(changed) == 2 * len(board.joints)
    assert all(a.split("=")[0] == b.split("=")[0] and a.split("=")[0].strip() in ("min_deg", "max_deg")
               for a, b in changed)
    assert got.joint("body_yaw_1").offset_rad == pytest.approx(math.radians(2.0))      # calibration kept
    assert got.legs[0].threshold_counts == 61


def test_one_joint_at_a_time_with_a_margin_and_a_note_where_the_gait_reaches_further(robot, monkeypatch, capsys):
    board = robot.board
    # body_pitch_3 (2XL430) swept -20 .. +70 deg, leg_lift_4 (AX-12A) -90 .. +95, margin 5:
    # ticks 2048 - 228 = 1820 is -20.044 deg, 2048 + 796 = 2844 is +69.978; 512 - 307 = 205 is
    # -90.029, 512 + 324 = 836 is +95.015
    op = Operator(robot, [[{"body_pitch_3": 1820}, {"body_pitch_3": 2844}],
                          [{"leg_lift_4": 205}, {"leg_lift_4": 836}]])
    monkeypatch.setattr(sys, "stdin", op)
    assert calibrate(["range", "--board", str(robot.board_path), "--each", "--margin-deg", "5",
                      "--joint", "leg_lift_4", "--joint", "body_pitch_3"]) == 0
    assert op.asked == 2
    out = capsys.readouterr().out
    got = boards.load_board(str(robot.board_path))
    assert (math.degrees(got.joint("body_pitch_3").min_rad), math.degrees(got.joint("body_pitch_3").max_rad)) == \
        pytest.approx((-15.0, 64.9), abs=1e-9)
    assert (math.degrees(got.joint("leg_lift_4").min_rad), math.degrees(got.joint("leg_lift_4").max_rad)) == \
        pytest.approx((-85.0, 90.0), abs=1e-9)
    assert got.joint("body_pitch_2").min_rad == board.joint("body_pitch_2").min_rad      # not asked: unchanged
    # the board's a_v_max_deg is 50: the vertical wave would take body_pitch_3 to -50, beyond -15
    assert "note: body_pitch_3 is now -15.0 .. +64.9 deg but the gait takes it to +-50 deg " \
           "(controller.a_v_max_deg)" in out
    assert out.index("body_pitch_3 ") < out.index("leg_lift_4 ")                      # board order, each as done


def test_a_joint_not_moved_or_not_through_neutral_writes_nothing(robot, monkeypatch, capsys):
    before = robot.board_path.read_bytes()
    robot.emulator.servo(13, 1).present_ticks = 512 + 30        # leg_yaw_1 left at +8.8 deg before the start
    op = Operator(robot, [[{"leg_yaw_1": 512 + 120}, {"leg_yaw_1": 512 + 30}]])      # +8.8 .. +35.2: all positive
    monkeypatch.setattr(sys, "stdin", op)
    assert calibrate(["range", "--board", str(robot.board_path), "--joint", "leg_yaw_1", "--joint", "leg_yaw_3"]) == 1
    out = capsys.readouterr().out
    assert "nothing written" in out and "leg_yaw_3 moved only 0.0 deg" in out
    assert "leg_yaw_1 reached +8.8 .. +35.2 deg" in out and "does not contain its neutral 0" in out
    assert robot.board_path.read_bytes() == before


def test_stopped_at_the_prompt_writes_nothing_and_leaves_torque_off(robot, monkeypatch):
    before = robot.board_path.read_bytes()
    monkeypatch.setattr(sys, "stdin", Operator(robot, [None]))
    with pytest.raises(KeyboardInterrupt):
        calibrate(["range", "--board", str(robot.board_path)])
    assert robot.board_path.read_bytes() == before and not any(s.torque_on for s in robot.servos)
    monkeypatch.setattr(sys, "stdin", Operator(robot, []))          # end of input: never confirmed
    assert calibrate(["range", "--board", str(robot.board_path)]) == 1
    assert robot.board_path.read_bytes() == before


def test_refused_for_a_shipped_board_an_unknown_joint_and_a_board_not_zeroed(tmp_path, capsys):
    assert main(["calibrate", "range", "--board", "centipede8"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "polypod board copy centipede8 PATH" in err
    mine = tmp_path / "c8.toml"
    assert main(["board", "copy", "centipede8", str(mine)]) == 0
    capsys.readouterr()
    assert main(["calibrate", "range", "--board", str(mine)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"run polypod calibrate zero --board {mine} first" in err
    boards.calibration_path_for(mine).write_text(CALIBRATION)
    assert main(["calibrate", "range", "--board", str(mine), "--joint", "knee_L1"]) == 2
    assert "--joint knee_L1: centipede8 has no such joint" in capsys.readouterr().err
    assert main(["calibrate", "range", "--board", str(mine), "--margin-deg", "25"]) == 2
    assert "give from 0 to 20" in capsys.readouterr().err


def test_the_limits_edit_replaces_two_values_and_keeps_comments_and_their_column():
    from polypod.boards import BoardError
    from polypod.boards.edit import set_joint_limits
    text = ("# my robot\n[joints.body_yaw_1]\nmodel = \"2xl430\"\nmin_deg = -60.0     # ASSUMPTION\r\n"
            "max_deg=60\n\n[joints.body_pitch_1]   # front\nmin_deg = -55.0\nmax_deg = 55.0\n")
    new, old = set_joint_limits(text, "b.toml", {"body_yaw_1": (-58.24, 7.0)})
    assert new == ("# my robot\n[joints.body_yaw_1]\nmodel = \"2xl430\"\nmin_deg = -58.2     # ASSUMPTION\r\n"
                   "max_deg=7.0\n\n[joints.body_pitch_1]   # front\nmin_deg = -55.0\nmax_deg = 55.0\n")
    assert old == {"body_yaw_1": ("-60.0", "60")}
    with pytest.raises(BoardError, match=r"b.toml: joints.leg_yaw_1.min_deg: not found"):
        set_joint_limits("[joints]\nleg_yaw_1 = { min_deg = -45.0, max_deg = 45.0 }\n", "b.toml",
                         {"leg_yaw_1": (-40.0, 40.0)})


def test_the_limits_edit_keeps_a_crlf_board_crlf_and_a_comment_with_a_line_separator_whole():
    """Hostile input 14: only "\\n" ends a TOML line; U+2028 inside a comment is text."""
    from polypod.boards.edit import set_joint_limits
    text = ("[joints.leg_lift_1]\r\nmodel = \"ax12a\"\r\nmin_deg = -75.0\r\n"
            "max_deg = 75.0  # was\u2028max_deg = 90 before the drum\r\n")
    new, old = set_joint_limits(text, "b.toml", {"leg_lift_1": (-70.0, 71.0)})
    assert new == ("[joints.leg_lift_1]\r\nmodel = \"ax12a\"\r\nmin_deg = -70.0\r\n"
                   "max_deg = 71.0  # was\u2028max_deg = 90 before the drum\r\n")
    assert old == {"leg_lift_1": ("-75.0", "75.0")}


def test_write_atomic_keeps_the_texts_own_line_ends(tmp_path):
    from polypod.boards.files import write_atomic
    path = tmp_path / "b.toml"
    write_atomic(path, "a = 1\r\nb = 2\r\n")
    assert path.read_bytes() == b"a = 1\r\nb = 2\r\n"
