"""The operator's first hour, as a new user meets it: a plain (non-editable) install,
run outside the checkout, with `polypod emulate` in one process standing in for the
robot and the hardware commands run against it from others."""
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "gait.period_s=1", "--set", "loop.ramp_s=0.2", "--set", "loop.stop_ramp_s=0.2"]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """polypod installed from the checkout as a user's `pip install .` would (a copy, not
    a link), run from a folder that is not the checkout."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(ROOT)], check=True, capture_output=True)
    env = dict(os.environ, PYTHONPATH=str(target))
    cwd = tmp_path_factory.mktemp("elsewhere")
    where = subprocess.run([sys.executable, "-c", "import polypod; print(polypod.__file__)"], env=env, cwd=cwd,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).is_relative_to(target), where      # the copy, not the checkout
    return env, cwd, target


def polypod(installed, *argv, timeout=120):
    env, cwd, _ = installed
    return subprocess.run([sys.executable, "-m", "polypod", *argv], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def read_until(proc, prefix, timeout_s=30.0):
    """The word after `prefix` on the first line that starts with it (the process is
    killed if it prints none in time, which ends the read)."""
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        for line in proc.stdout:
            if line.startswith(prefix):
                return line.split()[1]
    finally:
        timer.cancel()
    raise AssertionError(f"emulate printed no {prefix!r}: {proc.stderr.read()}")


@pytest.fixture(scope="module")
def robot(installed):
    env, cwd, _ = installed
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--board", "centipede12"], env=env, cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = read_until(proc, "port:")
        board = read_until(proc, "board:")
        yield proc, port, board
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=10)


@pytest.mark.slow
def test_every_hardware_command_works_against_the_emulator_from_a_plain_install(installed, robot):
    proc, port, board = robot
    assert Path(port).exists() and Path(board).is_file()

    doctor = polypod(installed, "doctor", "--board", board)
    assert doctor.returncode == 0, doctor.stdout + doctor.stderr
    assert "24 of 24 servos answer" in doctor.stdout and "MPR121 a at 0x5A" in doctor.stdout
    assert doctor.stdout.splitlines()[-1] == "doctor: ready to walk"

    # the ping timeout of a real wire is 1-2 ms; an emulator on a busy machine can take longer
    scan = polypod(installed, "calibrate", "scan", "--port", port, "--baud", "1000000", "--timeout-ms", "20")
    assert scan.returncode == 0, scan.stderr
    rows = [line.split() for line in scan.stdout.splitlines()[1:]]
    assert [int(r[0]) for r in rows] == sorted(10 * m + k for m in range(1, 7) for k in range(1, 5))

    walk = polypod(installed, "run", "--hardware", "--board", board, "--cycles", "1", *SHORT)
    assert walk.returncode == 0, walk.stderr
    cycle = next(line for line in walk.stdout.splitlines() if line.startswith("cycle 1:"))
    gamma = float(cycle.split("gamma ")[1].split(",")[0])
    assert gamma > 0.5                                    # the toes follow the lift motors: contact sensed
    assert "stop: completed" in walk.stdout.splitlines()[-1]

    bench = polypod(installed, "bench", "--quick", "--board", "centipede8")
    assert bench.returncode == 0, bench.stderr
    assert "hardware" in bench.stdout and "bytes written" in bench.stdout

    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
    assert not Path(board).exists()                       # its temporary folder is gone with it
