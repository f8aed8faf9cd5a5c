"""Board files: the shipped boards, and ONE line naming file, key and fix for each bad input."""
import math
import re
import subprocess
import sys

import pytest

from polypod import boards
from polypod.boards import BoardError, load_board


def test_shipped_boards_follow_the_paper():
    for name, n in (("centipede12", 6), ("centipede8", 4)):
        b = load_board(name)
        assert b.modules == n and len(b.joints) == 4 * n and len(b.legs) == 2 * n
        assert b.joint_names[:4] == ("body_yaw_1", "body_pitch_1", "leg_yaw_1", "leg_lift_1")
        assert b.leg_names[0] == "L1" and b.leg_names[n] == "R1"
        assert b.gait.period_s == 6.0 and b.gait.duty_factor == 0.5
        assert math.degrees(b.gait.body_amplitude_rad) == pytest.approx(30)
        assert math.degrees(b.controller.k_p_rad) == pytest.approx(90)
        assert math.degrees(b.controller.a_v_max_rad) == pytest.approx(50)
        assert all(leg.threshold_counts == 50 for leg in b.legs)
        assert {j.model for j in b.joints if j.role in ("body_yaw", "body_pitch")} == {"2xl430"}
        assert {j.model for j in b.joints if j.role in ("leg_yaw", "leg_lift")} == {"ax12a"}


def one_line_error(path_or_name, overrides=(), calibration=None):
    with pytest.raises(BoardError) as e:
        load_board(str(path_or_name), overrides, calibration)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("override,key,hint", [
    (["gait.speed=3"], "gait.speed", "unknown key"),
    (["gait.period_s='fast'"], "gait.period_s", "wrong type"),
    (["gait.period_s=0"], "gait.period_s", "from 0.1 to 60 seconds"),
    (["gait.period_s=-6"], "gait.period_s", "from 0.1 to 60 seconds"),
    (["gait.period_s=1e9"], "gait.period_s", "from 0.1 to 60 seconds"),
    (["loop.rate_hz=0"], "loop.rate_hz", "from 1 to 1000 Hz"),
    (["loop.rate_hz=0.001"], "loop.rate_hz", "from 1 to 1000 Hz"),
    (["loop.rate_hz=-100"], "loop.rate_hz", "from 1 to 1000 Hz"),
    (["loop.ramp_s=1e6"], "loop.ramp_s", "from 0 to 60 seconds"),
    (["buses.dxl.error_budget_s=1e300"], "buses.dxl.error_budget_s", "<= 10 seconds"),
    (["gait.duty_factor=0.6"], "gait.duty_factor", "0.5"),
    (["controller.a_v_max_deg=55"], "controller.a_v_max_deg", "50"),
    (["controller.update_every_cycles=0.7"], "controller.update_every_cycles", "0.5 or a whole number"),
    (["controller.mode='pid'"], "controller.mode", "open, feedback, model, seek"),
    (["joints.leg_yaw_2.id=21"], "joints.leg_yaw_2.id", "already body_yaw_2"),
    (["joints.leg_lift_1.max_deg=170"], "joints.leg_lift_1.max_deg", "-150..150"),
    (["joints.body_yaw_1.min_deg=-200"], "joints.body_yaw_1.min_deg", "-180..180"),
    (["joints.body_yaw_1.model='mx106'"], "joints.body_yaw_1.model", "ax12a, ax18a, xl430, 2xl430, xl330_m288"),
    (["joints.body_yaw_1.bus='b2'"], "joints.body_yaw_1.bus", "not a declared bus"),
    (["joints.body_yaw_1.orientation=2"], "joints.body_yaw_1.orientation", "+1 or -1"),
    (["joints.body_yaw_7.id=99"], "joints.body_yaw_7", "unknown joint"),
    (["legs.R2.electrode=0"], "legs.R2.electrode", "already used by L1"),
    (["legs.L1.chip='b'"], "legs.L1.chip", "not a declared chip"),
    (["legs.L7.electrode=11"], "legs.L7", "unknown leg"),
    (["robot.modules=true"], "robot.modules", "wrong type"),
])
def test_bad_override_names_set_key_and_fix(override, key, hint):
    msg = one_line_error("centipede12", override)
    assert msg.startswith(f"--set {override[0]}: ")       # the value came from --set, not from the file
    assert f": {key}:" in msg
    assert hint in msg


def test_missing_key(write_board):
    path = write_board(lambda s: re.sub(r"^period_s = .*\n", "", s, flags=re.M))
    msg = one_line_error(path)
    assert f"{path}: gait.period_s: missing" in msg


def test_missing_joint_and_leg_without_electrode(write_board):
    path = write_board(lambda s: s.replace('L3 = { chip = "a", electrode = 2 }\n', ""))
    assert "legs.L3: leg without electrode" in one_line_error(path)
    path = write_board(lambda s: re.sub(r"\[joints\.leg_lift_6\][^\[]*", "", s), filename="b.toml")
    assert "joints.leg_lift_6: missing" in one_line_error(path)


def test_unknown_section_and_bad_toml(write_board):
    path = write_board(lambda s: s + "\n[wheels]\nn = 4\n")
    assert "wheels: unknown section" in one_line_error(path)
    path = write_board(lambda s: s + "\n[gait\n", filename="c.toml")
    assert "not valid TOML" in one_line_error(path)


def test_unknown_board_lists_valid_ones():
    msg = one_line_error("centipede99")
    assert "unknown board 'centipede99'" in msg and "centipede12, centipede12_fsr, centipede12_xl330, centipede8" in msg


def test_override_parses_toml_values_and_is_validated():
    b = load_board("centipede12", ["gait.period_s=3", "controller.mode=open"])
    assert b.gait.period_s == 3.0 and b.controller.mode == "open"
    assert b.board_sha256 != load_board("centipede12").board_sha256
    assert "expected section.key=value" in one_line_error("centipede12", ["period_s"])


def test_calibration_file_applies_offsets_and_thresholds(write_board, tmp_path):
    path = write_board(lambda s: s)
    (tmp_path / "variant.calibration.toml").write_text(
        boards.format_calibration({"leg_yaw_2": 3.5}, {"R4": 70}, {"written": "test"}))
    b = load_board(str(path))
    assert math.degrees(b.joint("leg_yaw_2").offset_rad) == pytest.approx(3.5)
    assert b.joint("leg_yaw_1").offset_rad == 0.0
    assert {leg.name: leg.threshold_counts for leg in b.legs}["R4"] == 70
    assert b.calibration_sha256 and b.calibration_path.endswith("variant.calibration.toml")


@pytest.mark.parametrize("cal,key,hint", [
    ("[offsets_deg]\nbody_yaw_9 = 1.0\n", "offsets_deg.body_yaw_9", "no joint body_yaw_9"),
    ("[thresholds_counts]\nL9 = 40\n", "thresholds_counts.L9", "no leg L9"),
    ("[thresholds_counts]\nL1 = 0\n", "thresholds_counts.L1", "1..1023"),
    ("[offsets_deg]\nleg_yaw_1 = 45.0\n", "offsets_deg.leg_yaw_1", "calibrate zero"),
    ("[offsets_deg]\nleg_yaw_1 = 'x'\n", "offsets_deg.leg_yaw_1", "wrong type"),
    ("[magic]\nx = 1\n", "magic", "unknown section"),
])
def test_bad_calibration_entries(write_board, tmp_path, cal, key, hint):
    path = write_board(lambda s: s)
    cal_path = tmp_path / "variant.calibration.toml"
    cal_path.write_text(cal)
    msg = one_line_error(path)
    assert msg.startswith(f"{cal_path}: {key}:") and hint in msg


@pytest.mark.slow
def test_cli_reports_bad_board_in_one_line(cli_env):
    r = subprocess.run([sys.executable, "-m", "polypod", "run", "--set", "gait.duty_factor=0.25"],
                       capture_output=True, text=True, env=cli_env)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "gait.duty_factor" in lines[0] and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "polypod", "gait", "--board", "nosuch"],
                       capture_output=True, text=True, env=cli_env)
    assert r.returncode == 2 and "valid boards: centipede12, centipede12_fsr, centipede12_xl330, centipede8" in r.stderr
