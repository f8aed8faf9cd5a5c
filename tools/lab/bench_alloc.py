"""`polypod bench`: memory allocations a tick, counted at the C allocator.

Python has no allocation counter of its own (the debug allocator's serial numbers are a
build option), so the bench counts them where every Python allocation ends: a child
process runs with `PYTHONMALLOC=malloc` (all of Python's allocators go to the C
library's) and a preloaded shim of a few lines that counts each `malloc`, `calloc` and
`realloc` before handing it on. The shim is compiled here with the system's C compiler;
without one the figure is left out. Freelists (floats, tuples, frames) that Python
reuses without asking the allocator are not allocations and are not counted.

In the child the firmware walks a board, and a probe (`Hooks.probe`, once a tick) notes
the counter: the difference between two probes is one whole loop iteration, reads,
tick, write and sleep. The probe's own cost is measured the same way and taken off.
Two walks: the firmware alone over the loopback HAL (its own share), and the robot's
loop, the hardware backends over a real `polypod emulate`.
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile

SHIM_C = r"""
#include <stddef.h>
extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
unsigned long polypod_allocations = 0;
void *malloc(size_t n) { __atomic_add_fetch(&polypod_allocations, 1, __ATOMIC_RELAXED); return __libc_malloc(n); }
void *calloc(size_t k, size_t n) { __atomic_add_fetch(&polypod_allocations, 1, __ATOMIC_RELAXED); return __libc_calloc(k, n); }
void *realloc(void *p, size_t n) { __atomic_add_fetch(&polypod_allocations, 1, __ATOMIC_RELAXED); return __libc_realloc(p, n); }
"""
CYCLES = 3


def _compile_shim(folder: str) -> str:
    src, lib = os.path.join(folder, "count_alloc.c"), os.path.join(folder, "count_alloc.so")
    with open(src, "w") as f:
        f.write(SHIM_C)
    cc = os.environ.get("CC", "cc")
    try:
        done = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", lib, src], capture_output=True, text=True)
    except FileNotFoundError:
        raise RuntimeError(f"no C compiler ({cc}) to build the counting shim") from None
    if done.returncode:
        raise RuntimeError(f"{cc} could not build the counting shim: "
                           f"{(done.stderr.strip().splitlines() or ['no output'])[-1]}")
    return lib


def _child(backend: str, board_path: str) -> None:
    """In the counting process: walk, note the counter every tick, print per-tick figures."""
    import ctypes
    from array import array
    from polypod import boards
    from polypod.firmware.runtime import Firmware, Hooks
    from polypod.lab.bench import _quiet, ideal_loopback
    counter = ctypes.c_ulong.in_dll(ctypes.CDLL(None), "polypod_allocations")
    board = boards.load_board(board_path)
    if backend == "loopback":
        hal = ideal_loopback(board)
    else:
        from polypod.backends import build_hal
        hal = build_hal(board, "hardware")
    notes = array("Q", bytes(8 * 100_000))     # the counter at each tick: room for 3 cycles at 400 Hz
    at = [0]

    def probe(*_):
        notes[at[0]] = counter.value
        at[0] += 1

    for _ in range(1000):               # the probe alone, the same way
        probe()
    own = statistics.median(notes[k + 1] - notes[k] for k in range(999))
    at[0] = 0
    Firmware(board, hal, log=_quiet(), hooks=Hooks(probe=probe)).run(CYCLES)
    per_tick = sorted(notes[k + 1] - notes[k] - own for k in range(at[0] - 1))
    print(statistics.median(per_tick), statistics.fmean(per_tick), per_tick[-1], len(per_tick))


def _count(lib: str, backend: str, board_path: str) -> tuple:
    env = dict(os.environ, LD_PRELOAD=lib, PYTHONMALLOC="malloc")
    done = subprocess.run([sys.executable, "-m", "polypod.lab.bench_alloc", backend, board_path], env=env,
                          capture_output=True, text=True, timeout=300)
    if done.returncode:
        raise RuntimeError((done.stderr.strip().splitlines() or ["no output"])[-1])
    median, mean, worst, ticks = done.stdout.split()
    return float(median), float(mean), int(worst), int(ticks)


def run(board_name: str) -> list[str]:
    from polypod.lab.bench_footprint import emulated_board
    with tempfile.TemporaryDirectory(prefix="polypod-bench-alloc-") as tmp:
        try:
            lib = _compile_shim(tmp)
        except RuntimeError as e:
            return [f"allocations a tick: not measured ({e})"]
        lines = [f"allocations a tick (malloc/calloc/realloc calls, {CYCLES} cycles; median, mean, worst tick):"]
        try:
            median, mean, worst, ticks = _count(lib, "loopback", board_name)
            lines.append(f"  the firmware alone (loopback HAL): {median:.0f}, {mean:.1f}, {worst} over {ticks} ticks")
            with emulated_board(board_name, tmp) as board_path:
                median, mean, worst, ticks = _count(lib, "hardware", board_path)
            lines.append(f"  run --hardware's loop against polypod emulate: {median:.0f}, {mean:.1f}, {worst} "
                         f"over {ticks} ticks")
        except (RuntimeError, subprocess.TimeoutExpired) as e:
            lines.append(f"  did not walk: {e}")
    return lines


if __name__ == "__main__":
    _child(*sys.argv[1:3])
