"""Faults end in a named safe stop (exit 3), whatever raises: the serial adapter pulled
out mid-run (the emulator closes the pty's master side), the I2C bus gone, telemetry
that cannot be written; a stop request is honoured in every phase."""
import json
import os
import re
import threading
import time

import pytest

from polypod import boards
from polypod.emulators import board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.mpr121_model import MPR121Model, install
from polypod.firmware.telemetry import read_telemetry

# 25 Hz and a 12 ms reply allowance: the emulator is a Python thread on a shared, often
# loaded machine; `polypod budget` still lets 25 Hz through at 12 ms (42 Hz at most)
RATE_HZ, LATENCY_MS = 25, 12.0
SHORT = ["gait.period_s=1", f"loop.rate_hz={RATE_HZ}", "loop.ramp_s=0.2", "loop.stop_ramp_s=0.2"]
RAMP_FRAMES = 5                                  # ceil(0.2 s x 25 Hz), in and out


@pytest.fixture
def robot(tmp_path, monkeypatch):
    chip = MPR121Model(0x5A)
    buses = install(monkeypatch, {0x5A: chip})
    for e in range(12):
        chip.set_filtered(e, 20 if e % 2 else 240)
    with DynamixelEmulator(servos_for_board(boards.load_board("centipede12"))) as emu:
        path = board_file(tmp_path, emu.path, edit=lambda t: t.replace("latency_ms = 1.0", f"latency_ms = {LATENCY_MS}"))
        yield emu, buses, path


def when_walking(emu, action, sync_writes=2 + 2 * RAMP_FRAMES + 2 * 8):
    """Run `action` once the loop has sent `sync_writes` goal frames (past the ramp-in)."""
    def watch():
        t_end = time.monotonic() + 20
        while emu.transactions["sync_write"] < sync_writes and time.monotonic() < t_end:
            time.sleep(0.002)
        action()
    threading.Thread(target=watch, daemon=True).start()


def run_hardware(path, tmp_path, capsys, cycles="4"):
    from polypod.cli import main
    tele = tmp_path / "run.jsonl"
    argv = ["run", "--hardware", "--board", str(path), "--cycles", cycles, "--controller", "open:10",
            "--telemetry", str(tele)]
    for s in SHORT:
        argv += ["--set", s]
    code = main(argv)
    out = capsys.readouterr()
    return code, out, read_telemetry(str(tele))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["read", "sync_write"])
def test_the_usb_adapter_pulled_out_mid_run_is_a_fault_naming_the_device(robot, tmp_path, capsys, kind):
    emu, _, path = robot
    # a read: the SDK meets EIO flushing or reading the port (termios.error, SerialException);
    # a sync write: the write itself fails
    when_walking(emu, lambda: emu.unplug_at(kind, 1))
    code, out, (_, cycles, summary) = run_hardware(path, tmp_path, capsys)
    assert code == 3 and emu.unplugged.is_set(), out.err
    assert "Traceback" not in out.err and "stopping (fault)" in out.out and "torque off" in out.out
    assert summary["exit_code"] == 3 and summary["stop_reason"].startswith("fault: ")
    assert emu.path in summary["stop_reason"] and len(cycles) < 4
    fault = [line for line in out.err.splitlines() if "safe stop" in line]
    assert len(fault) == 1 and emu.path in fault[0]


@pytest.mark.slow
def test_the_i2c_bus_gone_mid_run_is_a_fault_naming_the_bus(robot, tmp_path, capsys):
    emu, buses, path = robot

    def remove():
        buses[0].removed = True       # ENODEV on every transfer: not one chip's NACK
    when_walking(emu, remove)
    code, out, (_, cycles, summary) = run_hardware(path, tmp_path, capsys)
    assert code == 3, out.err
    assert "/dev/i2c-1" in summary["stop_reason"] and "Traceback" not in out.err
    emu.drain()
    assert not any(s.torque_on for s in emu.servos)          # the servo bus still worked: torque off
    assert summary["final_goal_deg"] == [0.0] * 24           # ramped to neutral first


# ------------------------------------------------------------------ a stop in every phase
CHILD = r'''
import json, os, sys, types
from polypod import boards
from polypod.cli import main
from polypod.emulators import board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.mpr121_model import MPR121Model, install

out_dir, mark_kind, mark_n, argv = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
install(types.SimpleNamespace(setattr=setattr), {0x5A: MPR121Model(0x5A)})
with DynamixelEmulator(servos_for_board(boards.load_board("centipede12"))) as emu:
    dispatch = emu._dispatch
    def spy(*a):
        dispatch(*a)
        if emu.transactions[mark_kind] == mark_n:
            print("mark", flush=True)        # the parent sends its signal now
    emu._dispatch = spy
    path = board_file(out_dir, emu.path, edit=lambda t: t.replace("latency_ms = 1.0", "latency_ms = 12.0"))
    code = main([str(path) if a == "BOARD" else a for a in argv])
    emu.drain()
    json.dump({"code": code, "servos": [{"id": s.id, "model": s.model, "goals": [g for _, g in s.goal_history],
                                         "torque": [v for _, v in s.torque_history]} for s in emu.servos]},
              open(out_dir + "/emulator.json", "w"))
sys.exit(code)
'''


RUN = ["run", "--hardware", "--board", "BOARD", "--cycles", "2", "--set", f"loop.rate_hz={RATE_HZ}", "--set", "loop.ramp_s=2",
       "--set", "loop.stop_ramp_s=0.2", "--telemetry"]


def child(tmp_path, cli_env, kind, n, argv):
    import subprocess
    import sys
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    return subprocess.Popen([sys.executable, str(script), str(tmp_path), kind, str(n), *argv], env=cli_env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop_at(tmp_path, cli_env, kind, n):
    import signal
    proc = child(tmp_path, cli_env, kind, n, RUN + [str(tmp_path / "run.jsonl")])
    for line in proc.stdout:
        if line.strip() == "mark":
            proc.send_signal(signal.SIGINT)
            break
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "Traceback" not in err, err
    state = json.loads((tmp_path / "emulator.json").read_text())
    return state, out, read_telemetry(str(tmp_path / "run.jsonl"))[2]


@pytest.mark.slow
def test_sigint_at_the_first_ping_ends_with_nothing_moved(tmp_path, cli_env):
    state, out, summary = stop_at(tmp_path, cli_env, "ping", 1)
    assert state["code"] == 0 and summary["stop_reason"] == "SIGINT" and summary["cycles"] == 0
    assert all(1 not in s["torque"] for s in state["servos"])           # torque never on
    assert all(not s["goals"] for s in state["servos"])                 # no goal ever written
    assert "nothing moved" in out


@pytest.mark.slow
def test_sigint_during_the_ramp_in_ramps_back_from_where_the_joints_are(tmp_path, cli_env):
    # the ramp-in takes 2 s (50 frames); SIGINT at its 5th frame
    state, out, summary = stop_at(tmp_path, cli_env, "sync_write", 2 * (1 + 5))
    assert state["code"] == 0 and summary["stop_reason"] == "SIGINT" and summary["cycles"] == 0
    assert summary["final_goal_deg"] == [0.0] * 24
    ticks_per_deg = {"ax12a": 1023 / 300, "xl430": 4096 / 360, "2xl430": 4096 / 360}
    for s in state["servos"]:
        g = s["goals"]
        # goal = present at activation, then ramp-in frames, then the frames of the stop ramp
        assert 5 <= len(g) - 1 - RAMP_FRAMES < 30, (s["id"], len(g))
        steps = [abs(b - a) / ticks_per_deg[s["model"]] for a, b in zip(g, g[1:])]
        assert max(steps) < 10.0, (s["id"], steps)                     # no jump: at most 10 deg a frame
        assert s["torque"][-1] == 0


# ------------------------------------------------------------------ telemetry that cannot be written
def run_sim(cli_env, *args, limit_bytes=None):
    import resource
    import subprocess
    import sys

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return subprocess.run([sys.executable, "-m", "polypod", "run", "--terrain", "flat", *args], env=cli_env,
                          capture_output=True, text=True, timeout=120, preexec_fn=limit if limit_bytes else None)


@pytest.mark.slow
def test_a_file_size_limit_mid_run_is_a_fault_with_the_summary_on_stderr(tmp_path, cli_env):
    tel = tmp_path / "run.jsonl"
    r = run_sim(cli_env, "--cycles", "7", "--telemetry", str(tel), limit_bytes=8000)   # ulimit -f
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr and "stopping (fault)" in r.stdout and "torque off" in r.stdout
    err = r.stderr.splitlines()
    assert any(line.startswith("ERROR: safe stop: telemetry") and "File too large" in line for line in err)
    summary = json.loads(next(line for line in err if line.startswith('{"type":"summary"')))
    assert summary["exit_code"] == 3 and summary["stop_reason"].startswith("fault: telemetry")
    assert 1 <= summary["cycles"] < 7 and summary["final_goal_deg"] == [0.0] * 24
    _, cycles, on_disk = read_telemetry(str(tel))
    assert on_disk is None and len(cycles) <= summary["cycles"]


@pytest.mark.slow
def test_a_full_disk_before_the_first_move_is_a_fault_and_nothing_moves(tmp_path, cli_env):
    # the header is the first thing written, before anything moves: a limit below its
    # size fails it as a full disk would (polypod refuses /dev/full: it writes regular files only)
    r = run_sim(cli_env, "--cycles", "1", "--telemetry", str(tmp_path / "run.jsonl"), limit_bytes=200)
    assert r.returncode == 3 and "File too large" in r.stderr and "Traceback" not in r.stderr
    summary = json.loads(next(line for line in r.stderr.splitlines() if line.startswith('{"type":"summary"')))
    assert summary["ticks"] == 0 and summary["cycles"] == 0


@pytest.mark.slow
def test_ctrl_c_at_the_calibrate_zero_prompt_ends_the_line_and_says_so(tmp_path, cli_env):
    import signal
    proc = child(tmp_path, cli_env, "never", 0, ["calibrate", "zero", "--board", "BOARD"])
    seen = ""
    while not seen.endswith("nothing is written) "):
        c = proc.stderr.read(1)
        assert c, seen
        seen += c
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, seen + err
    assert err == "\npolypod: interrupted\n"
    assert not list(tmp_path.glob("*.calibration.toml"))


def test_ctrl_c_while_the_command_line_is_built_is_exit_130_not_a_traceback(monkeypatch, capsys):
    import polypod.cli as cli

    class Interrupted:
        def register(self, sub):
            raise KeyboardInterrupt       # Ctrl-C lands while a command module loads
    import importlib
    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module",
                        lambda name, *a: Interrupted() if name == "polypod.cli.gait" else real(name, *a))
    import signal
    before = signal.getsignal(signal.SIGINT)
    try:
        assert cli.main(["gait"]) == 130
    finally:
        signal.signal(signal.SIGINT, before)      # main ignores a second Ctrl-C on its way out
    assert capsys.readouterr().err == "\npolypod: interrupted\n"


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["gait"], ["run", "--cycles", "1", "--terrain", "flat"]])
def test_ctrl_c_at_any_moment_of_start_up_prints_no_traceback(cli_env, argv):
    import signal
    import subprocess
    import sys

    from pathlib import Path

    import polypod
    ours = Path(polypod.__file__).parent          # the entry points and the command line
    checked = 0
    for delay_s in (0.02, 0.06, 0.1, 0.15, 0.2, 0.3):
        proc = subprocess.Popen([sys.executable, "-m", "polypod", *argv], env=cli_env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay_s)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        # line 0: Python was still reading the module, before its first statement could run
        frames = [f for f, line in re.findall(r'File "([^"]+)", line (\d+)', err) if line != "0"]
        python_own = "Traceback" in err or "Could not import runpy module" in err
        if python_own and not any(Path(f).is_relative_to(ours) for f in frames):
            continue         # Python's own start-up (site, runpy) on a loaded machine: no polypod code ran yet
        assert "Traceback" not in err and proc.returncode in (0, 130, -signal.SIGINT), (delay_s, err)
        checked += 1
    assert checked >= 2      # the later moments always reach polypod's own code


@pytest.mark.slow
def test_every_mpr121_unplugged_early_in_cycle_1_gives_that_cycle_no_gamma(robot, tmp_path, capsys):
    emu, buses, path = robot

    def unplug():
        buses[0].models[0x5A].unplugged = True
    # activation (2 frames) and ramp-in (2 x 5 frames), then 5 of cycle 1's 25 ticks
    when_walking(emu, unplug, sync_writes=2 + 2 * RAMP_FRAMES + 2 * 5)
    code, out, (_, cycles, summary) = run_hardware(path, tmp_path, capsys, cycles="2")
    assert code == 0, out.err
    line = next(x for x in out.out.splitlines() if x.startswith("cycle 1:"))
    assert "gamma n/a (only" in line and "% of contact samples valid, 50 % needed)" in line
    assert cycles[0]["gamma"] is None and cycles[0]["contact_valid_share"] < 0.5
    assert summary["gamma_mean"] is None


# ------------------------------------------------------------------ one calibration reader
def hostile_calibration(tmp_path, kind):
    board = tmp_path / "robot.toml"
    board.write_text((boards.BOARDS_DIR / "centipede12.toml").read_text())
    cal = tmp_path / "robot.calibration.toml"
    if kind == "directory":
        cal.mkdir()
    elif kind == "dangling link":
        cal.symlink_to(tmp_path / "gone.toml")
    else:
        cal.write_text(kind + "\n")
    return board, cal


@pytest.mark.parametrize("kind", ["meta = 5", 'meta = "x"', "directory", "dangling link"])
@pytest.mark.parametrize("command", [["run", "--cycles", "1", "--terrain", "flat"], ["doctor"], ["calibrate", "zero"],
                                     ["calibrate", "contacts"]])
def test_every_command_refuses_a_calibration_file_that_is_not_one_naming_it(tmp_path, capsys, kind, command):
    from polypod.cli import main
    board, cal = hostile_calibration(tmp_path, kind)
    code = main([*command, "--board", str(board)])
    out = capsys.readouterr()
    assert code != 0
    said = [line for line in (out.out + out.err).splitlines() if str(cal) in line]
    assert said and ("error" in said[0] or "FAIL" in said[0]), out
    assert "Traceback" not in out.err and "not iterable" not in out.out + out.err
    if command[0] != "doctor":
        assert code == 2 and out.err.count("\n") == 1


# ------------------------------------------------------------------ outputs never overwrite inputs
@pytest.mark.parametrize("target", ["board", "board by a link", "calibration", "calibration not yet written",
                                    "terrain"])
def test_telemetry_onto_an_input_is_refused_and_the_input_kept(tmp_path, capsys, target):
    from polypod.cli import main
    board = tmp_path / "robot.toml"
    board.write_text((boards.BOARDS_DIR / "centipede12.toml").read_text())
    cal = tmp_path / "robot.calibration.toml"
    terrain = tmp_path / "ground.csv"
    terrain.write_text("0,1\n1,0\n")
    if target == "calibration":
        cal.write_text("[offsets_deg]\nbody_yaw_1 = 1.5\n")
    out = {"board": board, "calibration": cal, "calibration not yet written": cal, "terrain": terrain,
           "board by a link": tmp_path / "link.toml"}[target]
    if target == "board by a link":
        out.symlink_to(board)
    before = {p: p.read_bytes() for p in (board, cal, terrain) if p.exists()}
    code = main(["run", "--board", str(board), "--terrain-file", str(terrain), "--cycles", "1",
                 "--telemetry", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--telemetry" in err and "overwritten" in err
    assert {p: p.read_bytes() for p in (board, cal, terrain) if p.exists()} == before
    assert cal.exists() == (target == "calibration")
    assert main(["run", "--board", str(board), "--cycles", "1", "--snapshot", str(board)]) == 2
    assert "--snapshot" in capsys.readouterr().err and board.read_bytes() == before[board]


def test_plot_and_experiment_outputs_onto_their_inputs_are_refused(tmp_path, capsys):
    from polypod.cli import main
    tele = tmp_path / "gamma_av.png"            # a telemetry file named like one of plot's figures
    tele.write_text('{"type":"header","legs":["L1"]}\n')
    assert main(["plot", str(tele), "--out", str(tmp_path)]) == 2
    assert "overwritten" in capsys.readouterr().err and tele.read_text().startswith('{"type"')
    terrain = tmp_path / "ground.csv"
    terrain.write_text("0,1\n1,0\n")
    assert main(["experiment", "composite", "--sim", "kinematic", "--terrain-file", str(terrain),
                 "--plot", str(terrain)]) == 2
    assert "overwritten" in capsys.readouterr().err and terrain.read_text() == "0,1\n1,0\n"


# ------------------------------------------------------------------ numbers that cannot be meant
@pytest.mark.parametrize("argv,names", [
    (["run", "--cycles", "nan"], ["--cycles", "0 to 10000"]),
    (["run", "--cycles", "inf"], ["--cycles"]),
    (["run", "--cycles", "0.5"], ["--cycles", "whole number"]),
    (["run", "--cycles", "-1"], ["--cycles", "out of range"]),
    (["run", "--seed", "-3"], ["--seed"]),
    (["run", "--controller", "open:", "--cycles", "1"], ["open:", "open:20"]),
    (["run", "--set", "loop.rate_hz=0.001"], ["loop.rate_hz", "from 1 to 1000 Hz"]),
    (["run", "--set", "gait.period_s=inf"], ["gait.period_s", "finite"]),
    (["gait", "--rate-hz", "nan"], ["--rate-hz", "1 to 1000"]),
    (["gait", "--a-v-deg", "1e9"], ["--a-v-deg"]),
    (["calibrate", "scan", "--port", "/dev/null", "--baud", "12345"], ["--baud", "57600", "1000000"]),
    (["calibrate", "scan", "--port", "/dev/null", "--timeout-ms", "0"], ["--timeout-ms", "more than 0"]),
    (["calibrate", "scan", "--port", "/dev/null", "--timeout-ms", "-5"], ["--timeout-ms"]),
    (["calibrate", "set-id", "--port", "/dev/null", "--from", "1", "--to", "2", "--timeout-ms", "nan"],
     ["--timeout-ms"]),
    (["calibrate", "contacts", "--board", "centipede12", "--samples", "0"], ["--samples"]),
    (["model", "gamma", "--samples", "1e12"], ["--samples"]),
    (["model", "speed", "--bins", "0"], ["--bins"]),
    (["experiment", "composite", "--cycles", "nan"], ["--cycles"]),
    (["experiment", "composite", "--workers", "0"], ["--workers"]),
    (["experiment", "composite", "--seed", "-1"], ["--seed"]),
    (["sim-study", "params", "--seeds", "1e9"], ["--seeds"]),
])
def test_numbers_that_cannot_be_meant_are_refused_at_parse_time(capsys, argv, names):
    from polypod.cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert all(n in err for n in names), err


# ------------------------------------------------------------------ the simulator never hangs
def test_a_terrain_file_beyond_one_metre_is_refused_naming_the_line(tmp_path, capsys):
    from polypod.cli import main
    f = tmp_path / "absurd.csv"
    f.write_text("0,0\n1e200,-1e200\n")
    assert main(["run", "--terrain-file", str(f), "--cycles", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{f}:2" in err and "-100 to 100 cm" in err


SIM_CHILD = r'''
import math, sys
from polypod import boards
from polypod.firmware.controllers import make_controller
from polypod.firmware.runtime import Firmware
from polypod.sim.kinematic import KinematicSim, balance_velocity
from polypod.sim.terrain import make_terrain

# the velocity balance on absurd loads (what +-1e200 cm blocks gave): returns, whatever it returns
balance_velocity([(0.1, 0.0, 1e200, -1e200, 1e200), (-0.1, 0.05, -1e200, 1e200, 1e200)], (0.0, 0.0, 0.0), 1e-6, 0.25)
# a terrain grid past the file check (heights set after loading): the walk is a fault, not a hang
open(sys.argv[1], "w").write("0,0,0,0\n" * 30)
terrain = make_terrain("file:" + sys.argv[1])
terrain.grid.h[:] = 1e200
terrain.grid.h[::2] = -1e200
board = boards.load_board("centipede12", ["gait.period_s=1", "loop.rate_hz=50"])
res = Firmware(board, KinematicSim(board, terrain), make_controller(board, "open:20")).run(cycles=3)
print(res.exit_code, res.stop_reason)
'''


@pytest.mark.slow
def test_a_non_finite_simulator_state_is_a_fault_and_no_loop_spins_forever(tmp_path, cli_env):
    import subprocess
    import sys
    script = tmp_path / "sim.py"
    script.write_text(SIM_CHILD)
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "flat.csv")], env=cli_env, capture_output=True,
                       text=True, timeout=60)                  # before: 100 % CPU for ever
    assert r.returncode == 0, r.stderr
    code, reason = r.stdout.strip().split(" ", 1)
    assert code == "3" and "kinematic simulator" in reason and "no longer a number" in reason


# ------------------------------------------------------------------ two servos with one ID
def test_overlapping_replies_corrupt_each_other_as_on_a_real_bus():
    from polypod.emulators.dynamixel_emulator import collide, packet1
    a = packet1(33, 0)
    assert collide([(0, a)]) == a                                # alone: itself
    both = collide([(0, a), (3, a)])                             # a twin 3 bit times later
    assert both != a and both[:2] != b"\xff\xff"                 # not even the header survives
    # by hand: 0xFF, and 0xFF three bits later: the second start bit lands on data bit 2
    # of the first (low wins), the second byte's other bits under the first's stop bit and
    # the idle line: the UART reads one byte, 0xFF with bit 2 cleared
    assert collide([(0, b"\xff"), (3, b"\xff")]) == b"\xfb"


TWIN = 33       # leg_yaw_3 of centipede8: an AX-12A, and a second AX-12A with its ID


@pytest.fixture
def twins(tmp_path, monkeypatch):
    from polypod.emulators.dynamixel_emulator import ax12a
    b8 = boards.load_board("centipede8")
    install(monkeypatch, {0x5A: MPR121Model(0x5A)})
    with DynamixelEmulator(servos_for_board(b8) + [ax12a(TWIN)]) as emu:
        yield emu, board_file(tmp_path, emu.path, base="centipede8",
                              edit=lambda t: t.replace("latency_ms = 1.0", f"latency_ms = {LATENCY_MS}"))


def said(capsys) -> str:
    out = capsys.readouterr()
    return out.out + out.err


@pytest.mark.slow
@pytest.mark.parametrize("argv", [
    ["calibrate", "scan", "--port", "PORT", "--baud", "1000000", "--protocol", "1"],
    ["calibrate", "set-id", "--port", "PORT", "--from", str(TWIN), "--to", "99", "--yes"],
    ["calibrate", "setup", "--board", "BOARD", "--yes"],
    ["doctor", "--board", "BOARD"],
    ["run", "--hardware", "--board", "BOARD", "--cycles", "1", "--set", f"loop.rate_hz={RATE_HZ}"],
])
def test_two_servos_with_one_id_are_named_by_every_tool(twins, capsys, argv):
    from polypod.cli import main
    emu, path = twins
    code = main([emu.path if a == "PORT" else str(path) if a == "BOARD" else a for a in argv])
    text = said(capsys)
    assert code != 0 and f"possible duplicate ID {TWIN}: its replies overlap" in text, text
    assert emu.count("write") == 0 and emu.count("sync_write") == 0     # nothing renumbered, set up or moved
    assert all(s.id == TWIN for s in emu.servos if s.model == "ax12a" and s.id in (TWIN, 99))


# ------------------------------------------------------------------ every servo heard within its budget
@pytest.mark.slow
def test_an_xl430_silent_for_one_second_is_a_fault_as_an_ax12a_is(robot, tmp_path, capsys):
    emu, _, path = robot
    xl = emu.servo(21)                                       # body_yaw_2, a 2XL430 axis; budget 0.5 s

    def outage():
        xl.silent = True
        time.sleep(1.0)
        xl.silent = False
    when_walking(emu, lambda: threading.Thread(target=outage, daemon=True).start())
    code, out, (_, cycles, summary) = run_hardware(path, tmp_path, capsys)
    assert code == 3, out.err
    assert "body_yaw_2 (ID 21" in summary["stop_reason"] and "has not answered for" in summary["stop_reason"]


@pytest.mark.parametrize("sock, says", [
    ("LONG", "longer than a Unix socket's path can be (107)"),
    ("TEL", "is the --telemetry file"),
    ("PKG", "is inside the installed polypod package"),
])
def test_a_live_socket_that_cannot_be_is_refused_at_start(tmp_path, capsys, sock, says):
    from polypod import boards as b
    from polypod.cli import main
    tel = tmp_path / "run.jsonl"
    path = {"LONG": str(tmp_path / ("s" * 120)), "TEL": str(tel), "PKG": str(b.BOARDS_DIR / "x.sock")}[sock]
    assert main(["run", "--cycles", "1", "--telemetry", str(tel), "--live-socket", path]) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1 and not tel.exists() and not os.path.lexists(b.BOARDS_DIR / "x.sock")


def test_a_board_copy_with_a_long_name_is_written(tmp_path):
    """A 250-byte file name fits (255): the atomic writer's temporary name must fit as well."""
    from polypod.cli import main
    dst = tmp_path / ("b" * 245 + ".toml")
    assert main(["board", "copy", "centipede8", str(dst)]) == 0 and dst.is_file()
