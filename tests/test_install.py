"""What a user's install gives. `pip install .` (plain or editable) puts one top-level
package of ours, `polypod`, into site-packages, and the tests run against it. A plain
(non-editable) install from a copy of the checkout, run outside it, works against
`polypod emulate` in one process standing in for the robot, with the hardware commands
run against it from others, and keeps its shipped boards read-only. A missing extra is
named with the command that installs it."""
import os
import shutil
import signal
import subprocess
import sys
import threading
from importlib import metadata
from pathlib import Path

import pytest

import polypod

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "gait.period_s=1", "--set", "loop.ramp_s=0.2", "--set", "loop.stop_ramp_s=0.2"]


def test_the_distribution_has_one_top_level_package():
    dist = metadata.distribution("polypod")
    assert dist.read_text("top_level.txt").split() == ["polypod"]
    # an installed distribution records its files: every module of ours under polypod/
    # (an editable one records only its path hook; from a checkout, metadata may come
    # from the source's egg-info, which records no files: top_level.txt says it there)
    record = dist.read_text("RECORD") or ""
    ours = {Path(line.split(",")[0]).parts[0] for line in record.splitlines()
            if line.split(",")[0].endswith(".py") and not Path(line.split(",")[0]).name.startswith("__editable__")
            and not line.startswith("..")}
    assert ours <= {"polypod"}, ours


def test_the_subpackages_import_under_polypod():
    import polypod.boards
    import polypod.firmware
    import polypod.hal
    import polypod.sim
    names = [m.__name__ for m in (polypod.boards, polypod.hal, polypod.sim, polypod.firmware)]
    assert names == ["polypod.boards", "polypod.hal", "polypod.sim", "polypod.firmware"]
    assert polypod.__version__


@pytest.mark.slow
def test_a_missing_extra_is_named_with_the_command_that_installs_it_from_the_checkout(tmp_path, monkeypatch, capsys):
    from polypod.cli import main
    tel = tmp_path / "run.jsonl"
    assert main(["run", "--cycles", "1", "--terrain", "flat", "--telemetry", str(tel)]) == 0
    capsys.readouterr()
    monkeypatch.setitem(sys.modules, "matplotlib", None)          # as if the plot extra were not installed
    assert main(["plot", str(tel), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    # this test's polypod is installed from the checkout (editable or not): the hint installs from there
    assert err.endswith(f"plotting needs matplotlib: {sys.executable} -m pip install '{ROOT}[plot]'"), err


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """polypod installed from the checkout as a user's `pip install .` would (a copy, not
    a link), run from a folder that is not the checkout."""
    # from a copy of the sources, as a fresh clone has them (no build/ left over from an earlier build)
    source = tmp_path_factory.mktemp("clone") / "polypod"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".*", "build", "*.egg-info", "__pycache__"))
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(source)], check=True, capture_output=True)
    env = dict(os.environ, PYTHONPATH=str(target))
    cwd = tmp_path_factory.mktemp("elsewhere")
    where = subprocess.run([sys.executable, "-c", "import polypod; print(polypod.__file__)"], env=env, cwd=cwd,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).is_relative_to(target), where      # the copy, not the checkout
    return env, cwd, target


def run_installed(installed, *argv, timeout=120):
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

    doctor = run_installed(installed, "doctor", "--board", board)
    assert doctor.returncode == 0, doctor.stdout + doctor.stderr
    assert "24 of 24 servos answer" in doctor.stdout and "MPR121 a at 0x5A" in doctor.stdout
    assert doctor.stdout.splitlines()[-1] == "doctor: ready to walk"

    # the ping timeout of a real wire is 1-2 ms; an emulator on a busy machine can take longer
    scan = run_installed(installed, "calibrate", "scan", "--port", port, "--baud", "1000000", "--timeout-ms", "20")
    assert scan.returncode == 0, scan.stderr
    rows = [line.split() for line in scan.stdout.splitlines()[1:]]
    assert [int(r[0]) for r in rows] == sorted(10 * m + k for m in range(1, 7) for k in range(1, 5))

    info = run_installed(installed, "servo", "info", "--port", port, "--id", "13")
    assert info.returncode == 0, info.stderr
    assert info.stdout.splitlines()[0].split(None, 1) == ["model", "AX-12A (model 12), firmware 24"]

    walk = run_installed(installed, "run", "--hardware", "--board", board, "--cycles", "1", *SHORT)
    assert walk.returncode == 0, walk.stderr
    cycle = next(line for line in walk.stdout.splitlines() if line.startswith("cycle 1:"))
    gamma = float(cycle.split("gamma ")[1].split(",")[0])
    assert gamma > 0.5                                    # the toes follow the lift motors: contact sensed
    assert "stop: completed" in walk.stdout.splitlines()[-1]

    bench = run_installed(installed, "bench", "--quick", "--board", "centipede8")
    assert bench.returncode == 0, bench.stderr
    assert "hardware" in bench.stdout and "bytes written" in bench.stdout
    assert "run --hardware against polypod emulate" in bench.stdout and "ms a tick" in bench.stdout

    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
    assert not Path(board).exists()                       # its temporary folder is gone with it


def _tree(folder: Path) -> dict:
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
            and "__pycache__" not in p.parts}


@pytest.mark.slow
def test_a_shipped_board_is_read_only_from_a_plain_install(installed, tmp_path):
    env, cwd, target = installed
    before = _tree(target / "polypod")
    zero = run_installed(installed, "calibrate", "zero", "--board", "centipede12", "--yes")
    assert zero.returncode == 2
    assert zero.stderr.count("\n") == 1 and "polypod board copy centipede12 PATH" in zero.stderr
    doctor = run_installed(installed, "doctor", "--board", "centipede12")
    assert "polypod board copy centipede12" in doctor.stdout and "site-packages" not in doctor.stdout
    assert _tree(target / "polypod") == before                # nothing written into the installed package
    mine = tmp_path / "mine.toml"
    copy = run_installed(installed, "board", "copy", "centipede12", str(mine))
    assert copy.returncode == 0 and mine.read_bytes() == (target / "polypod/boards/centipede12.toml").read_bytes()
    again = run_installed(installed, "board", "copy", "centipede12", str(mine))
    assert again.returncode == 2 and "--force" in again.stderr
