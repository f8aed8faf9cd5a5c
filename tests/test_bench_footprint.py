"""The footprint bench's plumbing (polypod.lab.bench_footprint): what it reads from /proc
and how it refuses a tree to compare with. Its figures are benchmarks, never asserted."""
import os
import time

import pytest

from polypod.cli import main
from polypod.firmware.realtime import process_memory_mib
from polypod.lab import bench_footprint


def test_it_reads_a_process_cpu_and_memory_from_proc():
    before = bench_footprint._cpu_s(os.getpid())
    t_end = time.process_time() + 0.3
    while time.process_time() < t_end:
        pass
    assert bench_footprint._cpu_s(os.getpid()) - before >= 0.2       # clock ticks: 10 ms each
    memory = process_memory_mib(os.getpid())
    assert 10 < memory["resident"] < 4096 and memory["locked"] >= 0


def test_a_tree_to_compare_with_must_be_a_polypod_checkout(tmp_path, capsys):
    assert main(["bench", "--quick", "--against", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"polypod: error: --against {tmp_path}: not a polypod source tree (no pyproject.toml there); "
                   "give a checkout, e.g. git worktree add /tmp/old <commit>")
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "other"\nversion = "1"\n')
    with pytest.raises(ValueError, match="installs no polypod package"):
        bench_footprint._install(str(tmp_path), str(tmp_path / "site"))


def test_the_allocation_counter_counts_each_allocation_and_nothing_else(tmp_path):
    import shutil
    import subprocess
    import sys
    from polypod.lab import bench_alloc
    if not shutil.which("cc"):
        pytest.skip("no C compiler for the counting shim (the bench then says so)")
    lib = bench_alloc._compile_shim(str(tmp_path))
    child = ("import ctypes\n"
             "n = ctypes.c_ulong.in_dll(ctypes.CDLL(None), 'polypod_allocations')\n"
             "times, keep = [None] * 1000, []\n"
             "def count(work):\n"
             "    before = n.value\n"
             "    work()\n"
             "    return n.value - before\n"                  # reading the counter: one int object
             "def nothing(): pass\n"
             "def objects():\n"
             "    for _ in times: keep.append(object())\n"
             "def arithmetic():\n"
             "    x = 0\n"
             "    for _ in times: x = (x + 1) & 0x7F\n"       # integers to 128: never allocated
             "count(arithmetic)\n"
             "print(count(nothing), count(objects), count(arithmetic))\n")
    env = dict(os.environ, LD_PRELOAD=lib, PYTHONMALLOC="malloc")
    out = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True, check=True).stdout
    probe, objects, arithmetic = map(int, out.split())
    assert probe == 1
    assert 1000 + probe <= objects <= 1000 + probe + 40     # the objects, and the list growing (~30 times)
    assert arithmetic == probe + 1                           # the loop's list iterator


@pytest.mark.slow
def test_the_floor_loop_makes_a_hardware_ticks_exchanges_with_the_emulator(tmp_path):
    from polypod import boards
    from polypod.lab import bench_floor
    with bench_footprint.emulated_board("centipede12", str(tmp_path)) as board_path:
        tick = bench_floor._io_tick(boards.load_board(board_path))
        for _ in range(5):
            tick()          # each: a block read answered, a READ answered (else SystemExit), the goals
    with pytest.raises(SystemExit, match="centipede12_xl330 needs MPR121 toes and an AX-12A"):
        bench_floor._io_tick(boards.load_board("centipede12_xl330"))
