"""`polypod experiment ... --hardware` on the virtual robot of `polypod emulate`: the real
drivers over the emulator's pseudo-terminal and I2C socket, the operator's answers on
stdin (Enter, s, r, q, displacements typed or read from a tracking file), the rows
computed by hand from the displacements given, a second run resuming from the results
file, Ctrl-C at a prompt and during a walk in a real process."""
import json
import os
import re
import select
import signal
import subprocess
import sys
import time

import pytest

from polypod import boards
from polypod.cli import main
from polypod.emulators.robot import VirtualRobot

# centipede8: 4 modules of segment_length_m 0.12 (its board file): one body length is 0.48 m
BODY_LENGTH_M = 4 * 0.12
# a short gait so that a trial of one cycle takes about 1.5 s (the virtual robot loops at 50 Hz)
SHORT = {"period_s": "1.0", "ramp_s": "0.2", "stop_ramp_s": "0.2"}
PLACE = "place the robot at the start"


@pytest.fixture
def robot(tmp_path):
    text = boards.resolve("centipede8").read_text()
    for key, value in SHORT.items():
        text, n = re.subn(rf"(?m)^{key}\s*=\s*[^#\n]*", f"{key} = {value}   ", text)
        assert n == 1, key
    mine = tmp_path / "mine" / "c8.toml"
    mine.parent.mkdir()
    mine.write_text(text)
    with VirtualRobot(boards.load_board(str(mine)), tmp_path / "emu") as r:
        yield r


class Operator:
    """stdin as the operator answers: each item is an answer, or (what the operator does
    first, the answer)."""

    def __init__(self, answers):
        self.answers, self.asked = list(answers), 0

    def readline(self):
        if self.asked == len(self.answers):
            raise AssertionError(f"asked more than the {len(self.answers)} answers scripted")
        item = self.answers[self.asked]
        self.asked += 1
        if isinstance(item, tuple):
            item[0]()
            item = item[1]
        return item + "\n"


class SweepOperator:
    """stdin as an operator answers who reads the screen: walks the trials at the A_v in
    `metres` ({terrain: {a_v: metres}}) and types their displacement, skips the others.
    A trial asked again (one the loop did not walk at its rate on a loaded machine, not
    recorded) is answered again."""

    def __init__(self, metres):
        self.metres, self.asked = metres, 0

    def readline(self):
        self.asked += 1
        shown = sys.stderr.getvalue()       # capsys: what the screen shows so far (--json: prompts on stderr)
        prompt = shown.rstrip("\n").splitlines()[-1]
        terrain, a_v = re.findall(r"trial \d+ of \d+: terrain (\S+), controller open:(\d+)", shown)[-1]
        walked = self.metres[terrain].get(int(a_v))
        if "displacement from the start" in prompt:
            return f"{walked}\n"
        return "\n" if walked is not None or PLACE not in prompt else "s\n"


def on_robot(robot, monkeypatch, capsys, name, answers, *extra):
    operator = answers if isinstance(answers, SweepOperator) else Operator(answers)
    monkeypatch.setattr(sys, "stdin", operator)
    code = main(["experiment", name, "--hardware", "--board", str(robot.board_path), "--trials", "1",
                 "--cycles", "1", "--json", *extra])
    out = capsys.readouterr()
    assert code == 0, out.err
    if isinstance(operator, Operator):
        assert operator.asked == len(operator.answers), out.err       # every scripted answer was asked for
    return json.loads(out.out), out.err


def records(path):
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[0]["file"].startswith("polypod trial results")
    return lines[1:]


@pytest.mark.slow
def test_trials_on_the_robot_skip_redo_stop_and_resume_from_the_results_file(robot, tmp_path, monkeypatch, capsys):
    results, track = tmp_path / "robot.jsonl", tmp_path / "track.csv"
    # update-rate: four conditions (A_v updated every 1, 0.5, 2, 4 cycles), the first the baseline
    first = ["", "0.12",          # trial 1: walked, 0.12 m typed
             "s",                 # trial 2: skipped
             "", "0.5bl",         # trial 3: walked, half a body length typed ...
             "r", "0.30",         # ... then walked again: 0.30 m replaces it
             "q"]                 # trial 4: stop
    out, err = on_robot(robot, monkeypatch, capsys, "update-rate", first, "--results", str(results))
    assert out["sim"] == "hardware" and out["board"] == str(robot.board_path)
    rows = out["rows"]
    assert [r["update_every_cycles"] for r in rows] == [1, 0.5, 2, 4]
    assert [r["trials"] for r in rows] == [1, 0, 1, 0]
    # speed = displacement / body length / cycles: 0.12 / 0.48 = 0.25, 0.30 / 0.48 = 0.625 BL a cycle
    assert rows[0]["speed_blc_mean"] == pytest.approx(0.25) and rows[2]["speed_blc_mean"] == pytest.approx(0.625)
    assert rows[1]["speed_blc_mean"] is None and rows[3]["speed_blc_mean"] is None
    assert rows[2]["diff_blc"] == pytest.approx(0.375) and rows[2]["gain"] == pytest.approx(1.5)
    assert "stopped by the operator; 3 trials walked" in err and f"--results {results}" in err
    assert err.count("trial 4 of 4: ") == 2 and err.count("trial 3 of 4: ") == 1   # after the redo: trial 4 again
    assert "(r redo trial 3, s skip, q stop)" in err
    recs = records(results)
    assert len(recs) == 3 and recs[1]["key"] == recs[2]["key"]          # the redo appended, the later one counts
    assert [r["hardware"]["displacement_m"] for r in recs] == [0.12, 0.24, 0.30]
    assert [r["hardware"]["measured"] for r in recs] == ["typed in metres", "typed in body lengths",
                                                          "typed in metres"]
    for r in recs:
        assert r["trial"]["sim"] == "hardware" and r["trial"]["stop_on_tracking"] is True
        # gamma from the robot's own toe sensors: the mean of its legs' contact ratios, which follow the
        # lift servos (some legs in the air part of the cycle)
        (per_leg,) = r["hardware"]["per_leg"]
        assert sorted(per_leg) == ["L1", "L2", "L3", "L4", "R1", "R2", "R3", "R4"]
        assert r["gamma_mean"] == pytest.approx(sum(per_leg.values()) / 8, abs=1e-3)
        assert 0.3 < r["gamma_mean"] < 0.95 and r["cycle_points"][0][1] is None

    # the second run asks only for trials 2 and 4; trial 2's displacement comes from the tracking
    # file, first refused (written before the trial began), then read once written again
    track.write_text("time_s,x_m\n0,0\n1,9\n")

    def tracked():
        track.write_text("# from the tracker\ntime_s,x_m,y_m\n0.0,0.05,0.0\n0.8,0.12,0.01\n1.6,0.25,0.01\n")
    second = ["", "", (tracked, ""),   # trial 2: walked; the stale track refused; the new one read: 0.20 m
              "", "0.25bl",            # trial 4: walked, a quarter of a body length typed
              ""]                      # all walked: go on
    out, err = on_robot(robot, monkeypatch, capsys, "update-rate", second, "--results", str(results),
                        "--tracking", str(track))
    assert "update-rate: 2 of 4 trials already in" in err
    assert err.count(PLACE) == 2
    asked = re.findall(r"controller\.update_every_cycles=(\S+),", err)
    assert asked == ["0.5", "4"]
    assert "was last written before this trial began" in err
    rows = out["rows"]
    assert [r["trials"] for r in rows] == [1, 1, 1, 1]
    # 0.12 m, 0.20 m (0.25 - 0.05 in the track), 0.30 m, 0.25 BL
    assert [r["speed_blc_mean"] for r in rows] == pytest.approx([0.25, 0.20 / BODY_LENGTH_M, 0.625, 0.25])
    assert rows[3]["diff_blc"] == pytest.approx(0.0)
    recs = records(results)
    assert recs[3]["hardware"]["measured"] == f"tracking file {track}: 3 samples over 1.60 s"


@pytest.mark.slow
def test_an_av_sweep_on_the_robot_is_a_targets_file_identify_reads(robot, tmp_path, monkeypatch, capsys):
    from polypod.lab.identify import load_targets
    from polypod.lab.sample_study import A_V_DEG
    results, targets = tmp_path / "sweep.jsonl", tmp_path / "mine.toml"
    # metres at A_v 0, 20, 40 per terrain (the A_v identify compares); 10, 30, 50 are skipped
    metres = {"flat": (0.24, 0.288, 0.192), "rugose:0.17": (0.24, 0.36, 0.24), "rugose:0.32": (0.12, 0.18, 0.06)}
    operator = SweepOperator({terrain: dict(zip((0, 20, 40), m)) for terrain, m in metres.items()})
    out, err = on_robot(robot, monkeypatch, capsys, "av-sweep", operator, "--results", str(results),
                        "--targets", str(targets))
    rows = {(r["terrain"], r["a_v_deg"]): r for r in out["rows"]}
    assert rows[("flat", 20)]["speed_blc_mean"] == pytest.approx(0.6)       # 0.288 m / 0.48 m
    assert rows[("flat", 10)]["trials"] == 0 and rows[("rugose:0.32", 40)]["speed_blc_mean"] == pytest.approx(0.125)
    assert f"targets written to {targets}" in err
    obs = {(o["statistic"], o["terrain"], o["a_v_deg"]): o for o in load_targets(targets, A_V_DEG)}
    # speed gains over A_v 0 on the same repetition: flat 0.6 / 0.5 - 1, 0.4 / 0.5 - 1; R_g 0.17 0.75 / 0.5 - 1,
    # 0; R_g 0.32 0.375 / 0.25 - 1, 0.125 / 0.25 - 1; one repetition: tolerance 25 % of the value, at least 0.02
    for (terrain, a_v), gain in {("flat", 20): 0.2, ("flat", 40): -0.2, ("rugose:0.17", 20): 0.5,
                                 ("rugose:0.17", 40): 0.0, ("rugose:0.32", 20): 0.5, ("rugose:0.32", 40): -0.5}.items():
        o = obs[("speed_gain", terrain, a_v)]
        assert o["value"] == pytest.approx(gain) and o["tolerance"] == pytest.approx(max(0.02, 0.25 * abs(gain)))
        assert o["sense"] == "within" and "on the robot, board centipede8" in o["source"]
    # gamma and its gains from the robot's own sensors, as recorded
    gamma = {(r["trial"]["terrain"], r["trial"]["controller"]): r["gamma_mean"] for r in records(results)}
    assert obs[("gamma", "flat", 0.0)]["value"] == pytest.approx(gamma[("rugose:0", "open:0")])
    assert obs[("gamma_gain", "rugose:0.32", 40.0)]["value"] == pytest.approx(
        gamma[("rugose:0.32", "open:40")] / gamma[("rugose:0.32", "open:0")] - 1)
    assert obs[("gamma_change_with_rugosity", "rugose:0.17", 0.0)]["value"] == pytest.approx(
        gamma[("rugose:0.17", "open:0")] - gamma[("rugose:0", "open:0")])
    assert len(obs) == 3 * 5 + 2             # per terrain 2 x 2 gains and gamma; 2 changes from flat


def child(robot, tmp_path, cli_env, *extra):
    """`polypod experiment update-rate --hardware` in its own process, stdin and stderr piped."""
    argv = [sys.executable, "-m", "polypod", "experiment", "update-rate", "--hardware", "--board",
            str(robot.board_path), "--trials", "1", "--results", str(tmp_path / "r.jsonl"), *extra]
    return subprocess.Popen(argv, env=cli_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


def type_line(proc, line: bytes) -> None:
    proc.stdin.write(line + b"\n")
    proc.stdin.flush()


def wait_for(proc, text: str, seen: bytearray, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while text.encode() not in seen:
        left = deadline - time.monotonic()
        assert left > 0 and select.select([proc.stderr], [], [], left)[0], seen.decode()
        chunk = os.read(proc.stderr.fileno(), 4096)
        assert chunk, seen.decode()
        seen += chunk


@pytest.mark.slow
def test_ctrl_c_at_a_prompt_stops_with_130_and_keeps_what_was_walked(robot, tmp_path, cli_env):
    proc = child(robot, tmp_path, cli_env, "--cycles", "1")
    seen = bytearray()
    wait_for(proc, PLACE, seen)
    type_line(proc, b"")
    wait_for(proc, "body lengths (0.5bl): ", seen)
    type_line(proc, b"0.1")
    wait_for(proc, "trial 2 of 4", seen)
    wait_for(proc, "q stop): ", seen)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    err = seen.decode() + err.decode()
    assert proc.returncode == 130, err
    assert "interrupted, 1 of 4 trials finished, kept in" in err and err.endswith("\npolypod: interrupted\n")
    assert "Traceback" not in err and out == b""
    (rec,) = records(tmp_path / "r.jsonl")
    assert rec["hardware"]["displacement_m"] == 0.1


@pytest.mark.slow
def test_ctrl_c_while_walking_stops_the_robot_safely_and_records_nothing(robot, tmp_path, cli_env):
    proc = child(robot, tmp_path, cli_env, "--cycles", "3")
    seen = bytearray()
    wait_for(proc, PLACE, seen)
    type_line(proc, b"")
    wait_for(proc, "cycle 1: gamma", seen)             # walking, in its second cycle
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    err = seen.decode() + err.decode()
    assert proc.returncode == 130, err
    assert "torque off" in err and "interrupted, 0 of 4 trials finished" in err and "Traceback" not in err
    assert "cycle 3:" not in err and "displacement" not in err.split("cycle 1: gamma")[1]
    robot.emulator.drain()
    assert not any(s.torque_on for s in robot.emulator.servos)
    assert records(tmp_path / "r.jsonl") == []


@pytest.mark.parametrize("text, metres, how", [("0.12", 0.12, "typed in metres"), (" 0.12 m", 0.12, "typed in metres"),
                                               ("-.05", -0.05, "typed in metres"),
                                               ("0.5bl", 0.24, "typed in body lengths"),
                                               ("2 BL", 0.96, "typed in body lengths")])
def test_a_typed_displacement_is_metres_or_body_lengths(text, metres, how):
    from polypod.lab.trials import typed_displacement
    assert typed_displacement(text, BODY_LENGTH_M) == (pytest.approx(metres), how)


@pytest.mark.parametrize("text, says", [("", "not a displacement"), ("twelve", "not a displacement"),
                                        ("0.1 cm", "not a displacement"), ("nan", "not a displacement"),
                                        ("1e3", "not a displacement"), ("101", "at most 100 m"),
                                        ("300bl", "at most 100 m")])
def test_a_typing_slip_is_said_and_asked_again(text, says):
    from polypod.lab.trials import typed_displacement
    with pytest.raises(ValueError, match=says):
        typed_displacement(text, BODY_LENGTH_M)


@pytest.mark.parametrize("content, says", [
    ("t,x\n0,0\n1,1\n", "no header naming time_s and x_m"),
    ("time_s,x_m\n", "no header naming time_s and x_m, or no rows"),
    ("time_s,x_m\n0,0\n", "one sample"),
    ("time_s,x_m\n0,0\n0,1\n", "line 3: time_s 0 does not follow"),
    ("time_s,x_m\n0,0\n1,far\n", "line 3: time_s '1' or x_m 'far' is not a number"),
    ("time_s,x_m\n0,0\n1,150\n", "more than 100 m"),
])
def test_a_tracking_file_that_is_not_a_track_is_one_line(tmp_path, content, says):
    from polypod.lab.trials import track_displacement
    path = tmp_path / "track.csv"
    path.write_text(content)
    with pytest.raises(ValueError, match=re.escape(says)) as e:
        track_displacement(path, 0.0)
    assert "\n" not in str(e.value) and str(path) in str(e.value)


@pytest.mark.parametrize("argv, says", [
    (["av-sweep", "--hardware"], "--hardware needs --board PATH"),
    (["compliance", "--hardware", "--board", "centipede8"], "runs on a simulator only"),
    (["model-vs-sim", "--hardware", "--board", "centipede8"], "runs on a simulator only"),
    (["av-sweep", "--hardware", "--board", "centipede8", "--sim", "kinematic"], "--sim: simulator options"),
    (["av-sweep", "--hardware", "--board", "centipede8", "--workers", "2"], "--workers: simulator options"),
    (["av-sweep", "--hardware", "--board", "centipede8", "--legs", "12"], "has 8 legs"),
    (["av-sweep", "--tracking", "t.csv"], "--tracking is an option of --hardware"),
    (["av-sweep", "--prompts", "auto"], "--prompts auto is an option of --hardware"),
    (["av-sweep", "--hardware", "--board", "centipede8", "--prompts", "auto"], "--prompts auto needs --tracking"),
    (["av-sweep", "--board", "centipede8", "--legs", "12"], "has 8 legs; drop --legs with --board"),
    (["av-sweep", "--only", "a_v=20"], "--only a_v=20: give FIELD=VALUE[,VALUE...] with FIELD one of legs"),
    (["av-sweep", "--sim", "kinematic", "--only", "a_v_deg=25"], "--only: no condition of av-sweep matches; its "
                                                                "values: a_v_deg 0, 10, 20, 30, 40, 50"),
    (["kp-sweep", "--targets", "t.toml"], "av-sweep measures, not kp-sweep"),
])
def test_options_of_the_robot_that_cannot_work_are_one_line(capsys, argv, says):
    assert main(["experiment", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("polypod: error: ") and says in err and err.count("\n") == 1


def test_a_hardware_record_whose_speed_is_not_its_displacement_is_refused(tmp_path, capsys):
    from polypod.lab.runner import HEADER, read_results
    rec = {"key": "a" * 64, "trial": {"sim": "hardware", "cycles": 2.0}, "speed_blc": 0.25, "gamma_mean": 0.5,
           "a_v_deg_mean": 20.0, "cycle_points": [[0.5, None, 20.0], [0.5, None, 20.0]], "stalls": 0, "sim_s": 2.4,
           "hardware": {"displacement_m": 0.24, "measured": "typed in metres", "body_length_m": 0.48}}
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(HEADER) + "\n" + json.dumps(rec) + "\n")
    assert list(read_results(path)) == ["a" * 64]          # 0.24 m / 0.48 m / 2 cycles = 0.25 BL a cycle
    rec["hardware"]["displacement_m"] = 0.48
    path.write_text(json.dumps(HEADER) + "\n" + json.dumps(rec) + "\n")
    with pytest.raises(ValueError, match="line 2 is not a trial record .speed_blc 0.25 is not its displacement"):
        read_results(path)


def test_a_trial_on_the_robot_is_the_same_trial_on_another_port_but_not_with_other_settings(tmp_path):
    from polypod.lab.runner import trial_key
    from polypod.lab.trials import Trial
    text = (boards.BOARDS_DIR / "centipede8.toml").read_text()
    variants = {"usb0": text, "usb1": text.replace('device = "/dev/ttyUSB0"', 'device = "/dev/ttyUSB1"')
                .replace("i2c_bus = 1 ", 'i2c_bus = "/tmp/virtual/i2c.sock" '),
                "slower": text.replace("rate_hz = 100.0", "rate_hz = 50.0")}
    keys = {}
    for name, body in variants.items():
        assert name == "usb0" or body != text                   # each edit took
        folder = tmp_path / name
        folder.mkdir()
        (folder / "robot.toml").write_text(body)
        (folder / "robot.calibration.toml").write_text('[offsets_deg]\nleg_yaw_1 = 2.0\n')
        keys[name] = trial_key(Trial(str(folder / "robot.toml"), "flat", 0, 2, "open:10", sim="hardware"))
    assert keys["usb0"] == keys["usb1"] and keys["slower"] != keys["usb0"]
    (tmp_path / "usb1" / "robot.calibration.toml").write_text('[offsets_deg]\nleg_yaw_1 = 3.0\n')
    assert trial_key(Trial(str(tmp_path / "usb1" / "robot.toml"), "flat", 0, 2, "open:10", sim="hardware")) \
        != keys["usb0"]                                        # a new calibration is a new trial
    simulated = [trial_key(Trial(str(tmp_path / n / "robot.toml"), "flat", 0, 2, "open:10")) for n in ("usb0", "usb1")]
    assert simulated[0] != simulated[1]                        # a simulator's trial keeps the whole file


def test_a_tampered_record_that_adds_up_but_walks_1e300_m_is_refused(tmp_path):
    """Hostile input 14: displacement and speed consistent with each other, and absurd."""
    from polypod.lab.runner import HEADER, read_results
    rec = {"key": "a" * 64, "trial": {"sim": "hardware", "cycles": 2.0}, "speed_blc": 1e300 / 0.48 / 2,
           "gamma_mean": 0.5, "a_v_deg_mean": 20.0, "cycle_points": [[0.5, None, 20.0], [0.5, None, 20.0]],
           "stalls": 0, "sim_s": 2.4, "hardware": {"displacement_m": 1e300, "measured": "typed in metres",
                                                   "body_length_m": 0.48}}
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps(HEADER) + "\n" + json.dumps(rec) + "\n")
    with pytest.raises(ValueError, match="hardware.displacement_m 1e.300 or body_length_m 0.48 is beyond 100 m"):
        read_results(path)


def test_a_long_typed_answer_is_not_echoed_whole():
    from polypod.lab.trials import typed_displacement
    with pytest.raises(ValueError) as e:
        typed_displacement("z" * 10_000_000, 0.48)
    assert len(str(e.value)) < 200 and "(10000000 characters)" in str(e.value)


def test_auto_prompts_without_a_virtual_robot_to_place_itself_stop_saying_so(tmp_path, capsys, monkeypatch):
    import logging
    from polypod.lab.trials import OnTheRobot, Stop
    monkeypatch.setattr(OnTheRobot, "AUTO_WAIT_S", 0.2)
    robot = OnTheRobot(logging.getLogger("t"), 2, 1, str(tmp_path / "tracking.csv"), auto=True)
    with pytest.raises(Stop):
        robot._place(3)
    assert not (tmp_path / "tracking.place").exists()           # the request is not left behind
    assert "nobody placed the robot within 0.2 s" in capsys.readouterr().err


def test_auto_prompts_wait_for_the_track_of_a_walk_that_began_after_the_trial(tmp_path, monkeypatch):
    import logging
    import threading
    import time as _time
    from polypod.lab.trials import OnTheRobot
    track = tmp_path / "tracking.csv"
    started = _time.time()
    # the previous walk's track, written after this trial began (its walk ended late)
    track.write_text(f"time_s,unix_time_s,x_m\n0,{started - 5:.3f},0.0\n1,{started - 4:.3f},0.05\n")
    robot = OnTheRobot(logging.getLogger("t"), 2, 1, str(track), auto=True)

    def this_walk():
        _time.sleep(0.3)
        track.write_text(f"time_s,unix_time_s,x_m\n0,{started + 0.1:.3f},0.0\n9,{started + 9.1:.3f},0.42\n")
    threading.Thread(target=this_walk).start()
    metres, how = robot._tracked(started)
    assert metres == pytest.approx(0.42) and "2 samples over 9.00 s" in how
