"""Running many trials: a local process pool or a Dask cluster, a results file that
lets a study resume, progress on stderr, and a clean stop on Ctrl-C.

The one entry point, used by `polypod experiment` and `polypod sim-study`:

    run_trials(trials, *, workers=None, scheduler=None, results=None,
               stage="trials", progress=True) -> list[Outcome]

- `trials`: a sequence of `polypod.lab.trials.Trial`. Returns one `Outcome` per
  trial, in the order given (each outcome's `.trial` is the Trial given). Trials with
  the same key (below) run once and share the outcome.
- `workers`: processes on this machine (default: all cores; 1 runs in this process).
- `scheduler`: the address of a running Dask distributed scheduler
  ("tcp://host:8786"); trials then run on its workers (polypod installed on each).
  Needs the `cluster` extra; `workers` must then be None. A worker that dies: Dask
  runs its trials again elsewhere, and each trial is counted once.
- `results`: a path (JSON lines). Every outcome is appended as it completes (one
  line, flushed); trials whose key is already in the file are not run again, their
  stored outcome is returned. A torn last line (the process killed while writing
  it) is detected, dropped and its trial runs again.
- `stage`: the name progress shows ("av-sweep", "feedback: best fixed A_v, 8 legs").
- On SIGINT: queued trials are cancelled, local workers stopped, the finished ones
  are (with `results`) in the file; one line on stderr says what was kept, and
  `StudyInterrupted` (a KeyboardInterrupt) is raised. A second SIGINT meanwhile is
  ignored. Local workers ignore SIGINT (a Ctrl-C reaches the whole process group)
  and die with their parent, whatever signal ends it.

A trial gives the same outcome, bit for bit, on either executor: `run_trial` is a
pure function of the trial and seed. `trial_key(trial)` is the SHA-256 of the
trial's full definition: its fields, the board file's contents (not its name or
path), a terrain file's contents, every simulator parameter (defaults included) and
the polypod version. A checkout changed without a version bump reuses old results:
give a fresh file then.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import threading
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Iterator, Sequence

from polypod.lab.trials import Outcome, Trial, run_trial, trial_params


class StudyInterrupted(KeyboardInterrupt):
    def __init__(self, done: int, total: int):
        super().__init__(f"{done} of {total} trials finished")
        self.done, self.total = done, total


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        import argparse
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return n


def add_options(p) -> None:
    """The executor and results options every study command takes."""
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="processes on this machine (>= 1; default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the trials on a Dask cluster: the scheduler's address, e.g. tcp://host:8786 "
                        "(needs the 'cluster' extra)")
    p.add_argument("--results", default=None, metavar="PATH",
                   help="JSON-lines file: every finished trial is appended; a rerun runs only the missing ones")


# ---------------------------------------------------------------- keys and the file
def trial_key(t: Trial, _files: dict | None = None) -> str:
    from polypod import __version__, boards
    from polypod.sim.terrain import parse_terrain
    files = {} if _files is None else _files

    def digest(path) -> str:
        path = str(path)
        if path not in files:
            files[path] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        return files[path]
    fields = asdict(t)
    fields["board"] = digest(boards.resolve(t.board))
    grid = parse_terrain(t.terrain)[1]
    if grid:
        fields["terrain"] = "file:" + digest(grid)
    definition = {"trial": fields, "sim_params": asdict(trial_params(t)), "polypod": __version__}
    text = json.dumps(definition, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def _record(key: str, o: Outcome) -> str:
    d = asdict(o)
    d["trial"] = asdict(o.trial)
    return json.dumps({"key": key, **d}) + "\n"


def _outcome(rec: dict, trial: Trial) -> Outcome:
    return Outcome(trial, rec["speed_blc"], rec["gamma_mean"], rec["a_v_deg_mean"],
                   [tuple(p) for p in rec["cycle_points"]], rec["stalls"], rec["sim_s"])


def read_results(path) -> dict[str, dict]:
    """{key: record} of a results file; a torn last line is cut off the file (it is
    the trial being written when the process stopped)."""
    path = Path(path)
    if not path.exists():
        return {}
    if not path.is_file():
        raise ValueError(f"--results {path}: not a file; give a path to a results file (JSON lines)")
    data = path.read_bytes()
    lines = data.split(b"\n")
    complete, torn = lines[:-1], lines[-1]
    out = {}
    for n, line in enumerate(complete, 1):
        try:
            rec = json.loads(line)
            out[rec["key"]] = rec
            _outcome(rec, None)
        except (ValueError, KeyError, TypeError):
            if n == len(complete) and not torn:   # a last line that was never finished
                torn = line + b"\n"
                break
            raise ValueError(f"--results {path}: line {n} is not a trial record; give a results file "
                             f"written by polypod, or a new path") from None
    if torn:
        with open(path, "r+b") as f:
            f.truncate(len(data) - len(torn))
        print(f"{path}: dropped a torn last line (a trial cut off while being written); it runs again",
              file=sys.stderr)
    return out


# ---------------------------------------------------------------- executors
def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG: die with the parent


class _InProcess:
    def run(self, items) -> Iterator[tuple[str, Outcome]]:
        for key, t in items:
            yield key, run_trial(t)

    def stop(self) -> None:
        pass


class _Pool:
    def __init__(self, workers: int):
        from concurrent.futures import ProcessPoolExecutor
        self.ex = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)

    def run(self, items):
        from concurrent.futures import as_completed
        futures = {self.ex.submit(run_trial, t): key for key, t in items}
        for f in as_completed(futures):
            yield futures[f], f.result()
        self.ex.shutdown()

    def stop(self) -> None:
        # the pool's own processes (public as terminate_workers() from Python 3.14)
        procs = list((self.ex._processes or {}).values())
        self.ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(1.0)
            if p.is_alive():
                p.kill()


class _Dask:
    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("--scheduler needs the distributed package: pip install -e '.[cluster]' "
                             "(from the checkout)") from None
        try:
            self.client = Client(address, timeout="10s")
        except (OSError, TimeoutError, ValueError) as e:
            raise ValueError(f"--scheduler {address}: cannot reach a Dask scheduler there ({e})") from None
        self.futures: dict = {}

    def run(self, items):
        from distributed import as_completed
        self.futures = {self.client.submit(run_trial, t, pure=False): key for key, t in items}
        for f in as_completed(self.futures):
            yield self.futures[f], f.result()
        self.client.close()

    def stop(self) -> None:
        try:
            self.client.cancel(list(self.futures))
        finally:
            self.client.close(timeout=1)


def _executor(workers: int | None, scheduler: str | None, todo: int):
    if scheduler is not None:
        if workers is not None:
            raise ValueError("give --workers (this machine) or --scheduler (a Dask cluster), not both")
        return _Dask(scheduler)
    n = min(workers or os.cpu_count() or 1, todo)
    return _InProcess() if n <= 1 else _Pool(n)


# ---------------------------------------------------------------- progress
def _duration(s: float) -> str:
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600} h {s // 60 % 60:02d} min"
    return f"{s // 60} min {s % 60:02d} s" if s >= 60 else f"{s} s"


class Progress:
    """`stage: done/total trials, R/min, T left` on stderr (one updating line on a
    terminal, a line per tenth otherwise)."""

    def __init__(self, stage: str, total: int, before: int, on: bool, stream=None):
        self.stage, self.total, self.done, self.before, self.on = stage, total, before, before, on
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()
        self.shown = -1

    def line(self) -> str:
        ran, elapsed = self.done - self.before, time.monotonic() - self.t0
        text = f"{self.stage}: {self.done}/{self.total} trials"
        if ran and elapsed > 0:
            rate = ran / elapsed * 60
            text += f", {rate:.1f}/min, {_duration((self.total - self.done) / rate * 60)} left"
        return text

    def tick(self, k: int = 1) -> None:
        self.done += k
        if not self.on:
            return
        if self.tty:
            print("\r" + self.line().ljust(70), end="", file=self.stream, flush=True)
        elif self.done * 10 // self.total != self.shown:
            self.shown = self.done * 10 // self.total
            print(self.line(), file=self.stream, flush=True)

    def end(self) -> None:
        if self.on and self.tty:
            print(file=self.stream, flush=True)


# ---------------------------------------------------------------- the entry point
def run_trials(trials: Sequence[Trial], *, workers: int | None = None, scheduler: str | None = None,
               results: str | os.PathLike | None = None, stage: str = "trials",
               progress: bool = True) -> list[Outcome]:
    files: dict = {}
    keys = [trial_key(t, files) for t in trials]
    stored = read_results(results) if results is not None else {}
    out: list[Outcome | None] = [None] * len(trials)
    todo: dict[str, list[int]] = {}
    for i, (key, t) in enumerate(zip(keys, trials)):
        if key in stored:
            out[i] = _outcome(stored[key], t)
        else:
            todo.setdefault(key, []).append(i)
    total, before = len(trials), len(trials) - sum(len(v) for v in todo.values())
    if progress and results is not None and before:
        print(f"{stage}: {before} of {total} trials already in {results}; running {total - before}",
              file=sys.stderr)
    if not todo:
        return out  # type: ignore[return-value]
    meter = Progress(stage, total, before, progress)
    sink = open(results, "a") if results is not None else None
    executor = _executor(workers, scheduler, len(todo))
    try:
        for key, outcome in executor.run([(k, trials[v[0]]) for k, v in todo.items()]):
            # a Ctrl-C waits until the file and the count agree
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                if sink:
                    sink.write(_record(key, outcome))
                    sink.flush()
                for i in todo[key]:
                    out[i] = replace(outcome, trial=trials[i])
            finally:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
            meter.tick(len(todo[key]))
    except KeyboardInterrupt:
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            executor.stop()
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
        meter.end()
        done = sum(o is not None for o in out)
        kept = (f"kept in {results}; rerun with --results {results} to run the other {total - done}"
                if sink else "not kept (give --results PATH to keep finished trials)")
        print(f"{stage}: interrupted, {done} of {total} trials finished, {kept}", file=sys.stderr, flush=True)
        raise StudyInterrupted(done, total) from None
    except BaseException:
        executor.stop()
        raise
    finally:
        if sink:
            sink.close()
    meter.end()
    return out  # type: ignore[return-value]
