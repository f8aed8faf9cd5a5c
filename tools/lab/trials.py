"""Trials for experiments: one trial = one board, terrain, seed and controller walked
for some cycles. On a simulator (`run_trial`) it is deterministic for a seed;
`polypod.lab.runner` runs many (a process pool or a Dask cluster, a results file to
resume from). On the robot (`OnTheRobot`, the runner's executor there) the operator
places the robot before each trial and measures how far it went.

Conditions are compared on the same terrains: trial j of every condition uses seed
`base_seed + j` (paired), and differences are reported with the standard error of
the paired differences.
"""
from __future__ import annotations

import logging
import math
import os
import re
import signal
import statistics
import sys
import threading
import time
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path


@dataclass(frozen=True)
class Trial:
    board: str
    terrain: str
    seed: int
    cycles: float
    controller: str = "open:0"
    sim: str = "kinematic"
    overrides: tuple[str, ...] = ()
    sim_params: tuple[tuple[str, object], ...] = ()   # fields of the simulator's params to replace
    rigid_legs: bool = False                          # the simulator's rigid-leg variant
    coordination_shift_rad: float = 0.0
    stop_on_tracking: bool = False   # experiments count a jammed joint ("stall") and walk on


@dataclass
class Outcome:
    trial: Trial
    speed_blc: float                 # mean forward displacement per cycle, body lengths
    gamma_mean: float | None
    a_v_deg_mean: float
    cycle_points: list[tuple[float | None, float, float]] = field(default_factory=list)  # (gamma, BLC, A_v deg)
    stalls: int = 0
    sim_s: float = 0.0               # time the trial took on its clock (simulated, or the robot's), ramps included
    # on the robot: how far it went and how that was measured (OnTheRobot); None on a simulator
    hardware: dict | None = None


def sim_params_class(sim: str):
    if sim == "kinematic":
        from polypod.sim.kinematic import KinematicParams
        return KinematicParams
    from polypod.sim.physics_params import PhysicsParams
    return PhysicsParams


def trial_params(t: Trial):
    """The simulator parameters the trial runs with, defaults included (None on the robot)."""
    if t.sim == "hardware":
        return None
    params = replace(sim_params_class(t.sim)(), **dict(t.sim_params))
    return params.rigid_legs() if t.rigid_legs else params


def run_trial(t: Trial) -> Outcome:
    from polypod import boards
    from polypod.firmware.controllers import make_controller
    from polypod.firmware.gait import Gait
    from polypod.firmware.runtime import Firmware, Hooks
    from polypod.backends import build_hal
    from polypod.sim.terrain import make_terrain

    board = boards.load_board(t.board, t.overrides)
    hal = build_hal(board, t.sim, terrain=make_terrain(t.terrain, seed=t.seed), seed=t.seed, params=trial_params(t))
    log = logging.getLogger("polypod.trial")
    log.setLevel(logging.ERROR)
    fw = Firmware(board, hal, make_controller(board, t.controller), log=log,
                  hooks=Hooks(gait=Gait(board, coordination_shift_rad=t.coordination_shift_rad),
                              stop_on_tracking=t.stop_on_tracking))
    res = fw.run(t.cycles)
    if res.exit_code != 0:
        raise RuntimeError(f"trial {t} stopped: {res.stop_reason}")
    pts = [(c["gamma"], c["displacement_bl"], c["a_v_deg"]) for c in res.cycles]
    s = res.summary
    return Outcome(t, s["speed_blc_mean"], s["gamma_mean"], s["a_v_deg_mean"], pts, s["stalls"], hal.clock.now_s())


def default_executor(workers: int | None = None) -> Executor | None:
    """Processes over the machine's cores; None (in-process) for one worker. For jobs
    that are not Trials; trials go through `polypod.lab.runner.run_trials`."""
    workers = workers or os.cpu_count() or 1
    return None if workers == 1 else ProcessPoolExecutor(max_workers=workers)


def mean_std(values: list[float]) -> tuple[float, float]:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return math.nan, math.nan
    return statistics.fmean(vals), statistics.stdev(vals) if len(vals) > 1 else 0.0


def paired_difference(a: list[float], b: list[float]) -> tuple[float, float]:
    """Mean of a_j - b_j over paired trials and its standard error."""
    d = [x - y for x, y in zip(a, b) if x is not None and y is not None]
    if not d:
        return math.nan, math.nan
    se = statistics.stdev(d) / math.sqrt(len(d)) if len(d) > 1 else math.nan
    return statistics.fmean(d), se


# ---------------------------------------------------------------- on the robot
MAX_DISPLACEMENT_M = 100.0        # a typed or tracked displacement beyond this either way is a typing slip
_TYPED = re.compile(r"([+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+))\s*(m|bl)?", re.IGNORECASE)


class Stop(Exception):
    """The operator ended the session at a prompt (q, or the end of stdin)."""


def walk_on_robot(t: Trial, log):
    """Walk trial t on the robot its board describes: the hardware backend `polypod run
    --hardware` uses and the firmware with the trial's controller. A Ctrl-C or SIGTERM
    stops the robot safely (stop ramp, torque off) and is then a KeyboardInterrupt.
    Returns (board, RunResult, walk time in s, its start as Unix time)."""
    from polypod import boards
    from polypod.backends import build_hal
    from polypod.firmware.controllers import make_controller
    from polypod.firmware.runtime import Firmware, Hooks

    board = boards.load_board(t.board, t.overrides)
    fw = Firmware(board, build_hal(board, "hardware"), make_controller(board, t.controller), log=log,
                  hooks=Hooks(stop_on_tracking=True))
    signals = (signal.SIGINT, signal.SIGTERM) if threading.current_thread() is threading.main_thread() else ()
    stopped_by = []

    def stop(signum, frame):
        stopped_by.append(signum)
        fw.request_stop(signal.Signals(signum).name)
    previous = {sig: signal.signal(sig, stop) for sig in signals}
    started_unix_s, t0 = time.time(), time.monotonic()
    try:
        result = fw.run(t.cycles)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if stopped_by:
        raise KeyboardInterrupt
    return board, result, time.monotonic() - t0, started_unix_s


def _shown(text: str, limit: int = 40) -> str:
    """What the operator typed, for a one-line message: quoted, and cut if long."""
    text = text.strip()
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} characters)"


def typed_displacement(text: str, body_length_m: float) -> tuple[float, str]:
    """(metres, how) of what the operator typed: metres ("0.12", "0.12m") or body lengths ("0.5bl")."""
    m = _TYPED.fullmatch(text.strip())
    if not m:
        raise ValueError(f"{_shown(text)} is not a displacement: type metres (0.12) or body lengths (0.5bl)")
    value, unit = float(m.group(1)), (m.group(2) or "m").lower()
    metres = value * body_length_m if unit == "bl" else value
    if abs(metres) > MAX_DISPLACEMENT_M:
        raise ValueError(f"{_shown(text)} is {metres:g} m: give at most {MAX_DISPLACEMENT_M:g} m either way")
    return metres, ("typed in body lengths" if unit == "bl" else "typed in metres")


MAX_TRACKING_BYTES = 16 * 2 ** 20     # a trial's track at 1 kHz for an hour is a few tens of MB less than this


def track_displacement(path, since_unix_s: float) -> tuple[float, str]:
    """(metres, how) from a tracking file: a CSV whose header names `time_s` and `x_m`
    (other columns are ignored, lines starting with # too), one row per sample of the
    trial just walked, times increasing; the displacement is x_m at the last sample less
    x_m at the first. A file not written since the trial began is refused (the last
    trial's), and so is anything but a regular file (a FIFO would hang the trial) or one
    larger than MAX_TRACKING_BYTES; the rows are read one at a time, never all at once."""
    import csv
    import stat
    path = Path(path)
    fix = "write this trial's track there (time_s,x_m) and press Enter, or type the displacement"
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"tracking file {path} is not a regular file (a FIFO, a device, a folder?); {fix}")
        if st.st_size > MAX_TRACKING_BYTES:
            raise ValueError(f"tracking file {path} is {st.st_size / 2 ** 20:.0f} MB, more than one trial's track "
                             f"could be ({MAX_TRACKING_BYTES // 2 ** 20} MB); {fix}")
        if st.st_mtime < since_unix_s:
            raise ValueError(f"tracking file {path} was last written before this trial began; {fix}")
        with open(path, newline="", encoding="utf-8") as f:
            first, last, count = _track_ends(csv.DictReader(line for line in f if not line.lstrip().startswith("#")),
                                             path, fix)
    except OSError as e:
        raise ValueError(f"tracking file {path}: cannot read it ({e.strerror or e}); {fix}") from None
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"tracking file {path}: not a CSV file ({e}); {fix}") from None
    if count < 2:
        raise ValueError(f"tracking file {path}: one sample; a track needs at least two; {fix}")
    metres = last[1] - first[1]
    if abs(metres) > MAX_DISPLACEMENT_M:
        raise ValueError(f"tracking file {path}: x_m moves {metres:g} m: more than {MAX_DISPLACEMENT_M:g} m; {fix}")
    return metres, f"tracking file {path}: {count} samples over {last[0] - first[0]:.2f} s"


def _track_ends(rows, path, fix) -> tuple[tuple[float, float], tuple[float, float], int]:
    """The first and last (time_s, x_m) of the rows, and how many, each row checked."""
    first = last = None
    count = 0
    for n, row in enumerate(rows, 2):
        if count == 0 and not {"time_s", "x_m"} <= set(row):
            break
        try:
            t_s, x_m = float(row["time_s"]), float(row["x_m"])
        except (TypeError, ValueError):
            raise ValueError(f"tracking file {path}: line {n}: time_s {row['time_s']!r} or x_m {row['x_m']!r} is "
                             f"not a number; {fix}") from None
        if not (math.isfinite(t_s) and math.isfinite(x_m)) or (last and t_s <= last[0]):
            raise ValueError(f"tracking file {path}: line {n}: time_s {t_s:g} does not follow the line before or a "
                             f"value is not finite; {fix}")
        first = first or (t_s, x_m)
        last = (t_s, x_m)
        count += 1
    if not count:
        raise ValueError(f"tracking file {path}: no header naming time_s and x_m, or no rows; {fix}")
    return first, last, count


def _ask(text: str, at_end: str) -> str:
    """A question on stderr, the answer from stdin; at the end of stdin, `at_end` said
    and the trials stopped."""
    print(text, end="", file=sys.stderr, flush=True)
    line = sys.stdin.readline()
    if line == "":
        _say(at_end)
        raise Stop
    return line.strip()


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class OnTheRobot:
    """The executor of trials on the robot (`runner.run_trials(executor=...)`). Before
    each trial the operator places the robot at the start and answers: Enter walks it,
    s skips it (it stays to do), r walks the last one walked again (its new outcome
    replaces the old), q stops (what was walked is kept). After each walk the
    displacement is typed, in metres or body lengths, or read from `tracking`. A walk
    that faults is not recorded and asked for again. Ctrl-C at any moment is a
    KeyboardInterrupt (the robot stopped safely first when it was walking).

    `auto`: nobody at the keyboard, a virtual robot instead (`polypod emulate --physics`):
    every prompt is answered with Enter; before each walk the robot is asked to place
    itself at the start of the trial's terrain (`place_request`: "seed N" written beside
    the tracking file, which the robot takes away once placed); the displacement waits
    up to AUTO_WAIT_S for the track of a walk that began after the trial did; a trial
    that faults AUTO_ATTEMPTS times is skipped (left to do)."""

    AUTO_WAIT_S = 10.0
    AUTO_ATTEMPTS = 3    # a walk on rough ground jams now and then: three tries before it is left to do

    def __init__(self, log, trials_per_condition: int, first_seed: int, tracking: str | None = None,
                 auto: bool = False):
        self.log, self.per_condition, self.first_seed, self.tracking = log, trials_per_condition, first_seed, tracking
        self.auto = auto
        self.stopped = False              # q: nothing more is walked, in any later stage either
        self.walked = 0

    def run(self, items):
        items = list(items)
        k, last, terrain = 0, None, None
        faults: dict[int, int] = {}
        try:
            while not self.stopped and (k < len(items) or last is not None):
                if k < len(items) and items[k][1].terrain != terrain:
                    terrain = items[k][1].terrain
                    _say(f"-- terrain {terrain_name(terrain)}: put the robot on it")
                answer = self._before(items, k, last)
                if answer == "" and k == len(items):
                    return
                if answer == "s":
                    k += 1
                    continue
                j = last if answer == "r" else k
                outcome = self._trial(items[j][1], j + 1)
                if outcome is not None:
                    yield items[j][0], outcome
                    self.walked += 1
                    last, k = j, k + (answer != "r")
                elif self.auto:
                    faults[j] = faults.get(j, 0) + 1
                    if faults[j] >= self.AUTO_ATTEMPTS:
                        _say(f"  trial {j + 1} stopped {faults[j]} times: skipped (it stays to do)")
                        k += 1
        except Stop:
            self.stopped = True

    def stop(self) -> None:
        pass                              # nothing runs between trials: each walk ends safely itself

    def describe(self, t: Trial) -> str:
        over = f", {' '.join(t.overrides)}" if t.overrides else ""
        return (f"terrain {terrain_name(t.terrain)}, controller {t.controller}, {_cycles(t.cycles)}{over}, "
                f"repetition {t.seed - self.first_seed + 1} of {self.per_condition}")

    def _before(self, items, k: int, last: int | None) -> str:
        redo = f"r redo trial {last + 1}, " if last is not None else ""
        if k < len(items):
            _say(f"trial {k + 1} of {len(items)}: {self.describe(items[k][1])}")
            question, allowed = f"  place the robot at the start; Enter walks it ({redo}s skip, q stop): ", "sq"
        else:
            question, allowed = f"  all {len(items)} trials here walked; Enter goes on ({redo}q stop): ", "q"
        allowed += "r" if last is not None else ""
        if self.auto:
            _say(question + "(auto: Enter)")
            return ""
        while True:
            answer = _ask(question, "  stdin ended: stopping").lower()
            if answer == "q":
                raise Stop
            if answer == "" or answer in allowed:
                return answer
            _say(f"  {_shown(answer)}: press Enter or type one of {', '.join(allowed)}")

    def _trial(self, t: Trial, number: int) -> Outcome | None:
        if self.auto:
            self._place(t.seed)
        board, result, walk_s, started = walk_on_robot(t, self.log)
        if result.exit_code != 0 or not result.completed:
            _say(f"  trial {number} stopped: {result.stop_reason}; not recorded")
            return None
        s = result.summary
        gamma = "n/a" if s["gamma_mean"] is None else f"{s['gamma_mean']:.3f}"
        _say(f"  walked {_cycles(result.completed)} in {walk_s:.1f} s: gamma {gamma} (its toe sensors), "
             f"A_v {s['a_v_deg_mean']:.1f} deg")
        metres, how = self._displacement(board, started)
        bl = metres / board.body_length_m
        speed = bl / result.completed     # the firmware walks whole cycles: --cycles 2.5 is 3
        _say(f"  trial {number}: {metres:+.3f} m = {bl:+.3f} body lengths, {speed:+.3f} a cycle; recorded")
        hardware = {"displacement_m": metres, "measured": how, "body_length_m": board.body_length_m,
                    "started_unix_s": started, "per_leg": [c["per_leg"] for c in result.cycles],
                    "faulty_legs": sorted({leg for c in result.cycles for leg in c["faulty_legs"]})}
        points = [(c["gamma"], None, c["a_v_deg"]) for c in result.cycles]   # displacement: the whole trial's
        return Outcome(t, speed, s["gamma_mean"], s["a_v_deg_mean"], points, s["stalls"], walk_s, hardware)

    def _displacement(self, board, started_unix_s: float) -> tuple[float, str]:
        units = "metres (0.12) or body lengths (0.5bl)"
        question = (f"  displacement: Enter reads it from {self.tracking}, or type it in {units}: " if self.tracking
                    else f"  displacement from the start, forward, in {units}: ")
        if self.auto:
            return self._tracked(started_unix_s)
        while True:
            answer = _ask(question, "  stdin ended: stopping; this trial is not recorded")
            try:
                if answer == "" and self.tracking:
                    return track_displacement(self.tracking, started_unix_s)
                if answer:
                    return typed_displacement(answer, board.body_length_m)
            except ValueError as e:
                _say(f"  {e}")


    def _place(self, seed: int) -> None:
        """Ask the virtual robot to stand at the start of the trial's terrain; wait till it has."""
        from polypod.boards.files import write_atomic
        from polypod.emulators.physics_robot import place_request
        request = place_request(self.tracking)
        write_atomic(request, f"seed {seed}\n")
        give_up = time.monotonic() + self.AUTO_WAIT_S
        while request.exists():
            if time.monotonic() > give_up:
                request.unlink(missing_ok=True)
                _say(f"  nobody placed the robot within {self.AUTO_WAIT_S:g} s (--prompts auto is for the virtual "
                     f"robot of `polypod emulate --physics`, which takes {request}): stopping")
                raise Stop
            time.sleep(0.02)

    def _tracked(self, started_unix_s: float) -> tuple[float, str]:
        """The tracking file's displacement once it holds a walk that began after this
        trial did (auto prompts: the previous walk's track may still be written now)."""
        give_up = time.monotonic() + self.AUTO_WAIT_S
        while True:
            # this walk's track first, then its displacement: the file is not replaced again
            # before the next trial walks (the other order could pair an earlier walk's
            # displacement with this walk's start)
            try:
                if _track_began_unix_s(self.tracking) >= started_unix_s:
                    return track_displacement(self.tracking, started_unix_s)
                why = f"tracking file {self.tracking} holds an earlier walk"
            except ValueError as e:
                why = str(e)
            if time.monotonic() > give_up:
                _say(f"  {why}")
                _say(f"  no track of this trial within {self.AUTO_WAIT_S:g} s: stopping; this trial is not recorded")
                raise Stop from None
            time.sleep(0.1)


def _track_began_unix_s(path) -> float:
    """The Unix time the track's walk began: its first row's `unix_time_s` (the virtual
    robot's motion capture writes it); -inf where there is none to read (a FIFO or a
    device is never opened: it could hang the trial)."""
    import csv
    import stat
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return -math.inf
        with open(path, newline="", encoding="utf-8") as f:
            row = next(csv.DictReader(line for line in f if not line.lstrip().startswith("#")), None)
        return float(row["unix_time_s"]) if row and row.get("unix_time_s") else -math.inf
    except (OSError, ValueError, UnicodeDecodeError, csv.Error):
        return -math.inf


def _cycles(n: float) -> str:
    return f"{n:g} cycle{'' if n == 1 else 's'}"


def terrain_name(spec: str) -> str:
    """A terrain as the tables name it."""
    return "flat" if spec == "rugose:0" else spec
