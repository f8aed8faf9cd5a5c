"""The loop as a real-time task, as ros2_control's realtime_tools and ArduPilot's Linux
HAL run theirs: SCHED_FIFO, memory locked, the garbage collector out of the ticks, and
optionally pinned to CPUs.

`enter(priority, cpus)` asks the kernel for each and returns what it got, with one
warning line for each it refused (a laptop, a shell without `ulimit -r`): the robot
walks either way. Under systemd the unit grants exactly this, nothing more: it starts
the process at SCHED_FIFO 50 (CPUSchedulingPolicy=, which systemd applies itself, no
rlimit needed), lets it choose up to that (LimitRTPRIO=) and lock its memory
(LimitMEMLOCK=). `permitted(priority)` says beforehand whether this
process would get it, for `polypod doctor`.

`QuietCollector` keeps Python's cyclic collector out of the ticks: after start-up
everything alive is frozen (never scanned again) and automatic collection is off;
the young generations are collected at each cycle end, a point the benchmark
(`polypod bench`, real-time section) measures. Reference counting frees everything
else at once, as always.
"""
from __future__ import annotations

import ctypes
import gc
import os
import resource
import threading
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2     # <sys/mman.h>
M_ARENA_MAX = -8                   # <malloc.h>: one allocator arena, shared by every thread
THREAD_STACK_BYTES = 512 * 1024    # the threads beside the loop encode and write, never recurse deep
COLLECT_GENERATION = 1             # young and middle generations; the frozen old one is never scanned


@dataclass
class Realtime:
    """What the process got: for the log, the telemetry header and the tests."""

    priority: int = 0                  # the SCHED_FIFO priority held; 0 = normal scheduling
    memory_locked: bool = False
    cpus: tuple[int, ...] = ()         # () = the CPUs it had
    warnings: list[str] = field(default_factory=list)

    def line(self) -> str:
        policy = f"SCHED_FIFO priority {self.priority}" if self.priority else "normal scheduling"
        memory = "memory locked" if self.memory_locked else "memory not locked"
        cpus = f", CPUs {','.join(map(str, self.cpus))}" if self.cpus else ""
        return f"real-time: {policy}, {memory}{cpus}"

    def as_record(self) -> dict:
        return {"priority": self.priority, "memory_locked": self.memory_locked, "cpus": list(self.cpus)}


def _rlimit_text(limit: int) -> str:
    return "unlimited" if limit == resource.RLIM_INFINITY else str(limit)


def permitted(priority: int) -> tuple[bool, bool, str]:
    """(SCHED_FIFO at `priority` permitted, memory locking permitted, why) for this process."""
    rtprio = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    memlock = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    root = os.geteuid() == 0
    fifo = root or rtprio == resource.RLIM_INFINITY or rtprio >= priority
    lock = root or memlock == resource.RLIM_INFINITY
    why = f"RLIMIT_RTPRIO {_rlimit_text(rtprio)}, RLIMIT_MEMLOCK {_rlimit_text(memlock)}" + (", root" if root else "")
    return fifo, lock, why


def kernel_preempt_rt(sysfs_root: str = "/sys") -> bool:
    """True on a PREEMPT_RT kernel (sub-100 us wake-ups); /sys/kernel/realtime says so
    where the kernel exports it, the version string otherwise."""
    try:
        with open(os.path.join(sysfs_root, "kernel/realtime"), encoding="ascii") as f:
            return f.read().strip() == "1"
    except OSError:
        return "PREEMPT_RT" in os.uname().version


def enter(priority: int, cpus: tuple[int, ...] = ()) -> Realtime:
    """Ask for SCHED_FIFO at `priority` (0: leave scheduling alone), lock memory, pin to
    `cpus`. Never raises: what is refused is a warning in the result."""
    got = Realtime()
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            got.cpus = tuple(sorted(os.sched_getaffinity(0)))
        except OSError as e:
            got.warnings.append(f"real-time: CPUs {list(cpus)} refused ({e.strerror}): the loop runs on any CPU; "
                                f"this machine has CPUs 0..{(os.cpu_count() or 1) - 1} (board loop.cpu_affinity)")
    if priority <= 0:
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):   # given by the unit, refused by the board
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return got
    _, lock_permitted, limits = permitted(priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        got.priority = priority
    except OSError as e:
        got.warnings.append(f"real-time: SCHED_FIFO priority {priority} refused ({e.strerror}; "
                            f"{limits}): the loop runs with normal scheduling and its lateness "
                            f"grows under load; grant it with LimitRTPRIO={priority} (polypod.service does) "
                            f"or `ulimit -r {priority}`, or set loop.realtime_priority = 0 to ask for none")
    # MCL_FUTURE under a finite RLIMIT_MEMLOCK would make a later allocation fail: lock
    # only where the limit cannot be reached
    if not lock_permitted:
        got.warnings.append(f"real-time: memory not locked ({limits}): a page fault can delay a "
                            "tick; grant it with LimitMEMLOCK=infinity (polypod.service does)")
        return got
    libc = ctypes.CDLL(None, use_errno=True)
    # locked memory is all faulted in: keep what threads started later add small (the
    # recorder's writer; 8 MiB stacks and a 64 MiB malloc arena each by default)
    threading.stack_size(THREAD_STACK_BYTES)
    if hasattr(libc, "mallopt"):
        libc.mallopt(M_ARENA_MAX, 1)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        got.memory_locked = True
    else:
        got.warnings.append(f"real-time: memory not locked ({os.strerror(ctypes.get_errno())})")
    return got


def normal_scheduling() -> None:
    """The calling thread back at normal scheduling: a thread beside the loop (a writer)
    inherits the loop's SCHED_FIFO priority when the loop starts it, and must never
    compete with it at that priority."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))   # 0: the calling thread
    except (AttributeError, OSError):
        pass


def process_memory_mib(pid: int | str = "self", proc: str = "/proc") -> dict[str, float]:
    """{"resident": MiB, "locked": MiB} of a process (VmRSS, VmLck of its status file)."""
    out = {}
    with open(f"{proc}/{pid}/status", encoding="utf-8") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmLck"):
                out["resident" if key == "VmRSS" else "locked"] = int(value.split()[0]) / 1024
    return out


class QuietCollector:
    """Automatic collection off while walking; `collect()` at the points chosen for it."""

    def __init__(self):
        self._was_enabled = False
        self._started = False
        self.collections = 0

    def start(self) -> None:
        self._was_enabled = gc.isenabled()
        self._started = True
        gc.collect()
        gc.freeze()
        gc.disable()

    def collect(self) -> None:
        gc.collect(COLLECT_GENERATION)
        self.collections += 1

    def stop(self) -> None:
        """Back to automatic collection; a no-op when never started."""
        if not self._started:
            return
        self._started = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
