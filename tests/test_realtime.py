"""The loop as a real-time task: what it asks the kernel for, what it says when refused,
and the garbage collector kept out of the ticks."""
import errno
import gc
import json
import os
import subprocess
import sys

import pytest

from polypod.firmware import realtime


def test_a_refused_policy_is_a_warning_and_normal_scheduling(monkeypatch):
    def refuse(pid, policy, param):
        raise PermissionError(errno.EPERM, "Operation not permitted")
    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(realtime, "permitted", lambda prio: (False, False, "RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK 65536"))
    got = realtime.enter(50)
    assert got.priority == 0 and not got.memory_locked
    assert len(got.warnings) == 2
    assert "SCHED_FIFO priority 50 refused (Operation not permitted; RLIMIT_RTPRIO 0" in got.warnings[0]
    assert "LimitRTPRIO=50" in got.warnings[0] and "loop.realtime_priority = 0" in got.warnings[0]
    assert "memory not locked" in got.warnings[1] and "LimitMEMLOCK=infinity" in got.warnings[1]
    assert got.line() == "real-time: normal scheduling, memory not locked"


def test_priority_zero_asks_for_nothing_and_leaves_a_granted_policy(monkeypatch):
    calls = []
    monkeypatch.setattr(realtime.os, "sched_getscheduler", lambda pid: realtime.os.SCHED_FIFO)
    monkeypatch.setattr(realtime.os, "sched_setscheduler", lambda *a: calls.append(a[1]))
    got = realtime.enter(0)
    assert got.warnings == [] and got.priority == 0 and not got.memory_locked
    assert calls == [os.SCHED_OTHER]          # the unit's SCHED_FIFO, dropped as the board asks


def test_a_cpu_set_this_machine_lacks_is_a_warning(monkeypatch):
    got = realtime.enter(0, (4096,))
    assert got.cpus == () and "CPUs [4096] refused" in got.warnings[0]


def test_the_walk_runs_without_automatic_collection_and_collects_at_cycle_ends(board8):
    from polypod.firmware.runtime import Firmware, Hooks
    from polypod.hal.loopback import LoopbackHal
    assert gc.isenabled()
    seen = set()
    fw = Firmware(board8, LoopbackHal(board8), hooks=Hooks(probe=lambda *a: seen.add(gc.isenabled())))
    fw.run(3)
    assert seen == {False} and fw.collector.collections == 3
    assert gc.isenabled() and gc.get_freeze_count() == 0       # as it was before the run


@pytest.mark.slow
def test_a_paced_run_asks_for_real_time_and_says_what_it_got(tmp_path, cli_env):
    """`run --realtime` (the wall clock) asks for SCHED_FIFO 50; what this process may have
    decides whether it gets it, and the header records which."""
    fifo, lock, _ = realtime.permitted(50)
    tel = tmp_path / "t.jsonl"
    out = subprocess.run([sys.executable, "-m", "polypod", "run", "--realtime", "--cycles", "1", "--terrain", "flat",
                          "--set", "gait.period_s=0.5", "--set", "loop.ramp_s=0.1", "--set", "loop.stop_ramp_s=0.1",
                          "--telemetry", str(tel), "--live-socket", "off"],
                         capture_output=True, text=True, env=cli_env, timeout=120)
    assert out.returncode == 0, out.stderr
    header = json.loads(tel.read_text().splitlines()[0])
    assert header["realtime"]["priority"] == (50 if fifo else 0)
    assert header["realtime"]["memory_locked"] == lock
    log = out.stdout + out.stderr
    assert ("real-time: SCHED_FIFO priority 50" in log) == fifo
    assert ("SCHED_FIFO priority 50 refused" in log) == (not fifo)
    cycle = json.loads(tel.read_text().splitlines()[1])
    assert cycle["loop"]["lateness_ms"]["p99"] is not None           # measured on the wall clock
    assert len(cycle["present_age_s"]) == len(header["joints"])


@pytest.mark.slow
def test_an_unpaced_simulated_run_has_no_lateness_and_asks_for_nothing(tmp_path, cli_env):
    tel = tmp_path / "t.jsonl"
    out = subprocess.run([sys.executable, "-m", "polypod", "run", "--cycles", "1", "--terrain", "flat",
                          "--telemetry", str(tel), "--live-socket", "off"],
                         capture_output=True, text=True, env=cli_env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "late p99 n/a (virtual clock)" in out.stdout + out.stderr and "real-time:" not in out.stdout + out.stderr
    header, cycle = (json.loads(line) for line in tel.read_text().splitlines()[:2])
    assert "realtime" not in header
    assert cycle["loop"]["lateness_ms"] == {"p50": None, "p99": None, "max": None}


LOCKED_THREAD = """
import threading, time
from polypod.firmware.realtime import enter
def locked_kib():
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) for l in f if l.startswith("VmLck:"))
got = enter(1)
before = locked_kib()
t = threading.Thread(target=lambda: [bytearray(100_000) for _ in range(100)])
t.start(); t.join()
print(got.memory_locked, threading.stack_size(), locked_kib() - before)
"""


def test_a_thread_started_after_locking_adds_little_locked_memory(cli_env):
    """Locked memory is faulted in: a thread with the default 8 MiB stack (and its own
    64 MiB malloc arena) would add that much; the recorder's writer thread must not."""
    out = subprocess.run([sys.executable, "-c", LOCKED_THREAD], env=cli_env, capture_output=True, text=True,
                         timeout=60, check=True).stdout.split()
    if out[0] != "True":
        pytest.skip("this process may not lock memory here (not root, finite RLIMIT_MEMLOCK)")
    assert int(out[1]) == 512 * 1024
    assert int(out[2]) < 4 * 1024, f"a thread added {out[2]} KiB of locked memory"
