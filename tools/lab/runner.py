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
  runs its trials again elsewhere, and each trial is counted once. An address that
  does not answer as a Dask scheduler within `CONNECT_TIMEOUT_S`, a scheduler
  without a worker for `NO_WORKERS_TIMEOUT_S`, and one whose every worker left
  mid-study with none back within that time, are one-line errors (ValueError); the
  trials finished by then are in `results`.
- `results`: a path (JSON lines). Its first line says what the file is (`HEADER`);
  every outcome is appended as it completes (one line, flushed); trials whose key is
  already in the file are not run again, their stored outcome is returned, each record
  checked first (types, ranges, its means against its cycles). A torn last record (the
  process killed while writing it) is dropped and its trial runs again; nothing else is
  ever cut: a file that is not a results file, or has a line that is not a record, is
  refused as it is.
- `stage`: the name progress shows ("av-sweep", "feedback: best fixed A_v, 8 legs").
- `executor`: instead of the above, an object whose `run([(key, trial), ...])` yields
  `(key, outcome)` as trials finish and whose `stop()` ends it (the robot's operator,
  `polypod.lab.trials.OnTheRobot`, which shows its own progress). It may leave a trial
  out (its place in the list returned is None) or yield a key again (a trial walked
  again: the later outcome replaces the earlier, in the file too).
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
give a fresh file then. A trial on the robot (sim "hardware", run by `OnTheRobot`) is
keyed by its board's settings without the device paths (an adapter plugged back in as
another ttyUSB resumes the study) and by its calibration file's contents, and its record
has a `hardware` part (the displacement, how it was measured, the contacts per cycle);
its cycles carry no displacement of their own (it is measured over the whole trial).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import signal
import sys
import threading
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Iterator, Sequence

from polypod.boards import A_V_CAP_DEG
from polypod.boards.schema import show
from polypod.lab.trials import Outcome, Trial, run_trial, trial_params


class WorkersLeft(ValueError):
    """Every Dask worker left mid-study, and none came back in time."""


class StudyInterrupted(KeyboardInterrupt):
    def __init__(self, done: int, total: int):
        super().__init__(f"{done} of {total} trials finished")
        self.done, self.total = done, total


# ---------------------------------------------------------------- keys and the file
def trial_key(t: Trial, _files: dict | None = None) -> str:
    from polypod import __version__, boards
    from polypod.sim.terrain import parse_terrain
    files = {} if _files is None else _files

    def digest(path, read=Path.read_bytes) -> str:
        key = (str(path), read)
        if key not in files:
            files[key] = hashlib.sha256(read(Path(path))).hexdigest()
        return files[key]
    fields = asdict(t)
    board = boards.resolve(t.board)
    if t.sim == "hardware":
        # where the robot is plugged in is no part of the trial; its calibration
        # (offsets, toe thresholds) is
        fields["board"] = digest(board, _board_without_devices)
        cal = boards.calibration_path_for(board)
        fields["calibration"] = digest(cal) if cal.is_file() else None
    else:
        fields["board"] = digest(board)
    grid = parse_terrain(t.terrain)[1]
    if grid:
        fields["terrain"] = "file:" + digest(grid)
    params = trial_params(t)
    definition = {"trial": fields, "sim_params": asdict(params) if params is not None else None,
                  "polypod": __version__}
    text = json.dumps(definition, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def _board_without_devices(path: Path) -> bytes:
    """A board's settings without its device paths (`buses.*.device`, `sensors.i2c_bus`):
    an adapter plugged back in as another ttyUSB, or a new virtual robot's pseudo-terminal,
    is the same robot walking the same trials."""
    import tomllib
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    for bus in data.get("buses", {}).values():
        if isinstance(bus, dict):
            bus.pop("device", None)
    if isinstance(data.get("sensors"), dict):
        data["sensors"].pop("i2c_bus", None)
    return json.dumps(data, sort_keys=True, default=str).encode()


# The first line of a results file: what the file is, so that a file polypod did not write
# is never taken for one (and never cut: only a torn record of ours is ever dropped).
HEADER = {"file": "polypod trial results: JSON lines, one finished trial a line, keyed by a hash of the trial's "
                  "definition (polypod.lab.runner); give it again with --results to run only the missing trials",
          "format": 1}
_HEADER_LINE = (json.dumps(HEADER) + "\n").encode()
_RECORD_START = b'{"key": "'          # how every record line begins (see _record)
_FIELDS = ("speed_blc", "gamma_mean", "a_v_deg_mean", "cycle_points", "stalls", "sim_s")


def _record(key: str, o: Outcome) -> str:
    d = asdict(o)
    d["trial"] = asdict(o.trial)
    if d["hardware"] is None:             # a simulator's record: as before the robot's existed
        del d["hardware"]
    return json.dumps({"key": key, **d}) + "\n"


def _outcome(rec: dict, trial: Trial) -> Outcome:
    return Outcome(trial, rec["speed_blc"], rec["gamma_mean"], rec["a_v_deg_mean"],
                   [tuple(p) for p in rec["cycle_points"]], rec["stalls"], rec["sim_s"], rec.get("hardware"))


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_header(rec) -> bool:
    return (isinstance(rec, dict) and rec.get("format") == HEADER["format"]
            and str(rec.get("file", "")).startswith("polypod trial results"))


def record_problem(rec) -> str:
    """What is wrong with a trial record read back ("" if nothing): its key, its types and
    ranges, and each mean against the cycles it is the mean of (as the firmware sums them)."""
    if not isinstance(rec, dict):
        return "not a JSON object"
    key = rec.get("key")
    if not (isinstance(key, str) and re.fullmatch("[0-9a-f]{64}", key)):
        return f"key {show(key)} is not a trial key (64 hex digits)"
    missing = [k for k in _FIELDS if k not in rec]
    if missing:
        return "it has no " + ", ".join(missing)
    points = rec["cycle_points"]
    if not (isinstance(points, list) and all(isinstance(p, list) and len(p) == 3 for p in points)):
        return "cycle_points is not a list of [gamma, displacement BL, A_v deg] per cycle"
    eps = 1e-9
    robot = rec.get("hardware")
    if robot is not None:
        why = _robot_problem(rec, robot)
        if why:
            return why
    for i, (name, lo, hi) in enumerate((("gamma_mean", 0.0, 1.0), ("speed_blc", None, None),
                                        ("a_v_deg_mean", 0.0, A_V_CAP_DEG))):
        column = [p[i] for p in points]
        for what, v in [(name, rec[name])] + [(f"cycle_points[{k}][{i}]", c) for k, c in enumerate(column)]:
            if v is None:
                continue
            if not _is_number(v):
                return f"{what} {show(v)} is not a number"
            if lo is not None and not lo - eps <= v <= hi + eps:
                return f"{what} {show(v)} is outside {lo:g}..{hi:g}"
        given = [c for c in column if c is not None]
        if robot is not None and name == "speed_blc" and not given:
            continue                      # on the robot: measured over the whole trial (checked above)
        mean = sum(given) / len(given) if given else None
        if (mean is None) != (rec[name] is None) or (
                mean is not None and not math.isclose(mean, rec[name], rel_tol=eps, abs_tol=1e-12)):
            return f"{name} {show(rec[name])} is not the mean of its cycles ({show(mean)})"
    stalls, sim_s = rec["stalls"], rec["sim_s"]
    if not (isinstance(stalls, int) and not isinstance(stalls, bool) and stalls >= 0):
        return f"stalls {show(stalls)} is not a whole number >= 0"
    if not (_is_number(sim_s) and sim_s >= 0):
        return f"sim_s {show(sim_s)} is not a number >= 0"
    return ""


def _robot_problem(rec: dict, robot) -> str:
    """What is wrong with a record's `hardware` part: its displacement against its speed."""
    trial = rec.get("trial")
    if not (isinstance(robot, dict) and isinstance(robot.get("measured"), str) and isinstance(trial, dict)
            and trial.get("sim") == "hardware"):
        return "hardware is not a trial on the robot's record (measured, displacement_m, body_length_m)"
    d, bl, cycles = robot.get("displacement_m"), robot.get("body_length_m"), len(rec["cycle_points"])
    if not (_is_number(d) and _is_number(bl) and bl > 0 and cycles):
        return "hardware.displacement_m or body_length_m is not a number (> 0 a length), or it has no cycles"
    from polypod.lab.trials import MAX_DISPLACEMENT_M
    if abs(d) > MAX_DISPLACEMENT_M or bl > MAX_DISPLACEMENT_M:
        return (f"hardware.displacement_m {show(d)} or body_length_m {show(bl)} is beyond {MAX_DISPLACEMENT_M:g} m, "
                "which no trial on a robot walks (what a typed or tracked displacement may be)")
    if not (_is_number(rec["speed_blc"]) and math.isclose(rec["speed_blc"], d / bl / cycles, rel_tol=1e-9,
                                                          abs_tol=1e-12)):
        return f"speed_blc {show(rec['speed_blc'])} is not its displacement in body lengths a cycle"
    return ""


def _parse(line: bytes):
    """A JSON line, or None when it is not JSON (deep nesting included)."""
    try:
        return json.loads(line)
    except (ValueError, RecursionError):
        return None


def read_results(path) -> dict[str, dict]:
    """{key: record} of a results file, every record checked. Only a torn last record (the
    trial being written when the process stopped) is cut off the file; a file that is not a
    results file, or any other line that is not a record, is refused and left as it is."""
    path = Path(path)
    if not path.exists():
        return {}
    if not path.is_file():
        raise ValueError(f"--results {path}: not a file; give a path to a results file (JSON lines)")
    fix = "give a results file written by polypod, or a new path"
    data = path.read_bytes()
    if _HEADER_LINE.startswith(data):             # empty, or our first line cut off while written
        if data:
            _cut(path, 0, "its first line, cut off while being written")
        return {}
    lines = data.split(b"\n")
    complete, tail = lines[:-1], lines[-1]
    first = _parse(complete[0]) if complete else None
    # (files written before the first line existed begin with a record)
    if not (_is_header(first) or (first is not None and not record_problem(first))):
        raise ValueError(f"--results {path}: not a polypod results file (its first line does not say so); {fix}")
    out = {}

    def take(n: int, line: bytes) -> str:
        rec = _parse(line)
        why = "not JSON" if rec is None else record_problem(rec)
        if not why:
            out[rec["key"]] = rec
        return why
    for n, line in enumerate(complete[1:] if _is_header(first) else complete, 2 if _is_header(first) else 1):
        why = take(n, line)
        if why:
            raise ValueError(f"--results {path}: line {n} is not a trial record ({why}); the file was changed "
                             f"since polypod wrote it, or is not polypod's: {fix}")
    if tail:
        n = len(complete) + 1
        if not take(n, tail):                     # whole but for its newline: keep it, end the line
            with open(path, "ab") as f:
                f.write(b"\n")
        elif tail.isascii() and (tail.startswith(_RECORD_START) or _RECORD_START.startswith(tail)):
            _cut(path, len(data) - len(tail), "a torn last line (a trial cut off while being written); it runs again")
        else:
            raise ValueError(f"--results {path}: line {n} is not a trial record (and cannot be one cut off while "
                             f"being written); {fix}")
    return out


def _cut(path: Path, size: int, what: str) -> None:
    with open(path, "r+b") as f:
        f.truncate(size)
    print(f"{path}: dropped {what}", file=sys.stderr)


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


CONNECT_TIMEOUT_S = 10.0       # a scheduler answers in milliseconds; this allows a slow or loaded network
NO_WORKERS_TIMEOUT_S = 60.0    # for workers still starting (`dask worker ADDRESS` on each machine)
WORKERS_CHECK_S = 2.0          # while no trial finishes: how often the scheduler is asked for its workers


def scheduler_address(address: str) -> tuple[str, int]:
    """(host, port) of `tcp://HOST:PORT` (or `HOST:PORT`); any other address is one line."""
    from urllib.parse import urlsplit
    parts = urlsplit(address if "://" in address else "tcp://" + address)
    try:
        port = parts.port
    except ValueError:                        # not a number, or beyond 65535
        port = None
    if parts.scheme != "tcp" or not parts.hostname or not port or parts.path not in ("", "/") or parts.query:
        raise ValueError(f"--scheduler {address}: give a Dask scheduler's address as tcp://HOST:PORT, e.g. "
                         "tcp://10.0.0.5:8786 (`dask scheduler` prints it); other protocols (ucx, tls, ws, inproc) "
                         "are not supported")
    return parts.hostname, port


def _probe(address: str, host: str, port: int, timeout_s: float) -> None:
    """Connect and read the first message within timeout_s, bounded in size: a Dask server
    speaks first (its handshake: an 8-byte little-endian length, then that many bytes
    beginning with a frame count and the frames' lengths). distributed itself waits for
    ever on a port that accepts and says nothing, and allocates whatever length other
    bytes spell, so what is not a scheduler is told here, in one line."""
    import socket
    import struct
    deadline = time.monotonic() + timeout_s
    not_dask = (f"--scheduler {address}: answers, but not in Dask's protocol: not a Dask scheduler (another "
                "server on that port?); give the address `dask scheduler` prints")
    try:
        conn = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as e:
        raise ValueError(f"--scheduler {address}: cannot connect ({e.strerror or e}); is a Dask scheduler "
                         "running there (`dask scheduler` prints its address)?") from None
    got = b""

    def read(n: int) -> bytes:
        nonlocal got
        want = len(got) + n
        while len(got) < want:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            conn.settimeout(left)
            chunk = conn.recv(min(want - len(got), 65536))
            if not chunk:
                raise ConnectionError
            got += chunk
        return got[want - n:want]
    with conn:
        try:
            (size,) = struct.unpack("<Q", read(8))
            if not 16 <= size <= 1 << 20:
                raise ValueError(not_dask)
            body = read(size)
            (frames,) = struct.unpack_from("<Q", body)
            if not 1 <= frames <= 64 or 8 * (1 + frames) > size:
                raise ValueError(not_dask)
        except TimeoutError:
            raise ValueError(f"--scheduler {address}: accepts connections but said nothing in {timeout_s:g} s"
                             if not got else not_dask + f" (it stopped mid-message for {timeout_s:g} s)") from None
        except OSError:                        # closed or reset
            raise ValueError(not_dask if got else f"--scheduler {address}: closes every connection at once: "
                             "not a Dask scheduler, or one refusing clients") from None


class _Dask:
    def __init__(self, address: str):
        self.address = address
        host, port = scheduler_address(address)
        try:
            from distributed import Client
        except ImportError:
            from polypod import install_hint
            raise ValueError(f"--scheduler needs the distributed package: {install_hint('cluster')}") from None
        _probe(address, host, port, CONNECT_TIMEOUT_S)
        try:
            self.client = Client(address if "://" in address else f"tcp://{address}", timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as e:
            raise ValueError(f"--scheduler {address}: cannot reach a Dask scheduler there ({e})") from None
        self.futures: dict = {}
        try:
            self.client.wait_for_workers(1, timeout=NO_WORKERS_TIMEOUT_S)
        except TimeoutError:
            self.client.close(timeout=1)
            raise ValueError(f"--scheduler {address}: no worker joined in {NO_WORKERS_TIMEOUT_S:g} s; start some "
                             f"(`dask worker {address}` on each machine, polypod installed there) and run again") \
                from None

    def run(self, items):
        from distributed import wait
        self.futures = {self.client.submit(run_trial, t, pure=False): key for key, t in items}
        pending, alone_since = set(self.futures), None
        while pending:
            try:
                done, pending = wait(pending, timeout=WORKERS_CHECK_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                # Dask keeps a task without a worker waiting for ever: see to it here
                if self.client.nthreads():
                    alone_since = None
                elif alone_since is None:
                    alone_since = time.monotonic()
                elif time.monotonic() - alone_since >= NO_WORKERS_TIMEOUT_S:
                    raise WorkersLeft(f"--scheduler {self.address}: every worker left, and none joined in "
                                      f"{NO_WORKERS_TIMEOUT_S:g} s, with {len(pending)} of {len(self.futures)} "
                                      f"trials unfinished; start workers (`dask worker {self.address}`)") from None
                continue
            for f in done:
                try:
                    # a result still on a worker that dies now is computed again: meanwhile
                    # the trial is pending again, under the watch above
                    value = f.result(timeout=WORKERS_CHECK_S)
                except TimeoutError:
                    pending.add(f)
                    continue
                yield self.futures[f], value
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
def _kept(results, done: int, total: int) -> str:
    return (f"{done} of {total} trials finished, " + (
        f"kept in {results}; rerun with --results {results} to run the other {total - done}"
        if results is not None else "not kept (give --results PATH to keep finished trials)"))


def run_trials(trials: Sequence[Trial], *, workers: int | None = None, scheduler: str | None = None,
               results: str | os.PathLike | None = None, stage: str = "trials",
               progress: bool = True, executor=None) -> list[Outcome]:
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
    meter = Progress(stage, total, before, progress and executor is None)   # one of its own says where it is
    sink = open(results, "a") if results is not None else None
    try:
        if sink and sink.tell() == 0:
            sink.write(_HEADER_LINE.decode())
            sink.flush()
        executor = executor or _executor(workers, scheduler, len(todo))
    except BaseException:
        if sink:
            sink.close()
        raise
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
    except WorkersLeft as e:
        executor.stop()
        meter.end()
        raise WorkersLeft(f"{e}; {_kept(results, sum(o is not None for o in out), total)}") from None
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
        print(f"{stage}: interrupted, {_kept(results, done, total)}", file=sys.stderr, flush=True)
        raise StudyInterrupted(done, total) from None
    except BaseException:
        executor.stop()
        raise
    finally:
        if sink:
            sink.close()
    meter.end()
    return out  # type: ignore[return-value]
