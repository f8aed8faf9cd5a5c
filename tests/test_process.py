"""`polypod run` as a real process: signals end in the safe-stop sequence; a killed
process leaves every completed cycle in its telemetry."""
import json
import signal
import subprocess
import sys

import pytest

from polypod.firmware.telemetry import read_telemetry

pytestmark = pytest.mark.slow   # the fast subset (-m "not slow") leaves this module out

FAST = ["--terrain", "flat", "--realtime", "--cycles", "0", "--set", "gait.period_s=0.5",
        "--set", "loop.ramp_s=0.2", "--set", "loop.stop_ramp_s=0.3"]


def start(tmp_path, env):
    tel = tmp_path / "run.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "run", *FAST, "--telemetry", str(tel)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    return proc, tel


def test_sigterm_ends_in_safe_stop_and_exit_0(tmp_path, cli_env, wait_for_cycles):
    proc, tel = start(tmp_path, cli_env)
    wait_for_cycles(tel, 2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    lines = out.splitlines()
    stop = next(i for i, x in enumerate(lines) if x.startswith("stopping (SIGTERM): ramp to the neutral pose"))
    assert lines[stop + 1] == "torque off"
    assert lines[-1].startswith("summary:") and "stop: SIGTERM" in lines[-1]
    header, cycles, summary = read_telemetry(str(tel))
    assert summary["stop_reason"] == "SIGTERM" and summary["exit_code"] == 0
    assert summary["final_goal_deg"] == [0.0] * 24          # ramped to neutral before torque off
    assert [c["cycle"] for c in cycles] == list(range(1, len(cycles) + 1))


def test_sigint_too(tmp_path, cli_env, wait_for_cycles):
    proc, tel = start(tmp_path, cli_env)
    wait_for_cycles(tel, 1)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0 and "stopping (SIGINT)" in out


def test_sigkill_keeps_every_completed_cycle(tmp_path, cli_env, wait_for_cycles):
    proc, tel = start(tmp_path, cli_env)
    wait_for_cycles(tel, 3)
    proc.send_signal(signal.SIGKILL)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    printed = [int(x.split()[1].rstrip(":")) for x in out.splitlines() if x.startswith("cycle ")]
    header, cycles, summary = read_telemetry(str(tel))
    assert summary is None                                   # it never got to write one
    assert header["board"] == "centipede12" and header["terrain"] == "flat"
    assert [c["cycle"] for c in cycles] == list(range(1, len(cycles) + 1))
    # every cycle it reported is on disk; it was killed once cycle 3 was on disk, so it had
    # printed cycle 2 at least (a cycle's line is printed right after its record is written,
    # so the kill may fall between cycle 3's record and its line)
    assert len(cycles) >= 3 and len(cycles) >= max(printed) >= 2
    for line in tel.read_text().splitlines()[:-1]:
        json.loads(line)                                     # every line but a torn last one is whole
