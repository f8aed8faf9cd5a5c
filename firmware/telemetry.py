"""Telemetry: a header line, then one JSON line per gait cycle, then a summary.

Each line is flushed when written, so a crash (even SIGKILL) loses at most the running
cycle, and fsynced, so a power cut does too. A cycle line's fsync is done by a thread of
its own: the disk's wait (tens of ms on an SD card) is never the loop's. The header, a
fault and the summary are fsynced before `write` returns. The cycle line is
`CycleRecord` below; docs/telemetry.md describes every line and key.
A line that cannot be written (disk full, file size limit, I/O error) is a fault
(`TelemetryError`: the firmware stops safely, exit 3); the lines after it, the
summary among them, go to stderr so they are not lost.
"""
from __future__ import annotations

import json
import math
import sys
import threading
from dataclasses import dataclass

from polypod.boards.files import Stream
from polypod.firmware.realtime import normal_scheduling

SCHEMA_VERSION = 1      # the header's `schema`: raised when a key changes meaning or goes


@dataclass
class CycleRecord:
    """One `cycle` line, in the order written. Angles in degrees, times in seconds; per-leg
    and per-joint lists in the board's order (the header's `legs`, `joints`)."""

    cycle: int                         # from 1
    t_s: float                         # the cycle's end on the HAL's clock
    gamma: float | None                # contact ratio; None when too few stance samples were read
    contact_valid_share: float | None  # share of ideal-stance samples with a valid reading
    a_v_deg: float                     # A_v in force: time mean of the controller's target
    a_v_applied_mean_deg: float        # time mean of the A_v applied (after the blend)
    a_v_next_deg: float                # the controller's A_v for the next cycle
    displacement_bl: float | None      # forward displacement in body lengths; None on hardware
    x_m: float | None                  # position along the initial heading; None on hardware
    per_leg: dict                      # leg -> its own contact ratio
    faulty_legs: list                  # legs left out of gamma (a stuck electrode)
    contact_map: dict                  # leg -> 48 bins: "1" contact, "0" none, "?" unknown
    counts: dict                       # leg -> [min, max] raw counts of the cycle
    goal_deg: list                     # the last tick's goals
    present_deg: list                  # each joint's latest present angle (None: never read)
    present_age_s: list                # how long before the cycle's end each was read
    loop: dict                         # ticks, lateness_ms and compute_ms (p50, p99, max), overruns, missed_periods
    events: list                       # dropped replies, clamps, servo errors, stalls, sensor resets
    health: dict                       # the backend's health (servos, chips, counters, ...)

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _clean(v):
    """JSON has no NaN/inf: they become null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


class TelemetryError(RuntimeError):
    """The telemetry file could not be written; `source` is its path."""

    def __init__(self, message: str, source: str):
        super().__init__(message)
        self.source = source


class Telemetry:
    """`publisher` (firmware/publish.py), if given, gets every record too: the live page."""

    def __init__(self, path: str | None, publisher=None):
        self.path = path
        self.publisher = publisher
        self.failed = False         # a write failed: later lines go to stderr
        self._f = Stream(path) if path else None
        self._syncer: _Syncer | None = None

    def write(self, kind: str, record: dict) -> None:
        if self.publisher is not None:
            self.publisher.send(kind, record)
        if self._f is None and not self.failed:
            return
        line = json.dumps(_clean({"type": kind, **record}), separators=(",", ":")) + "\n"
        if self.failed:
            sys.stderr.write(line)
            return
        if self._syncer is not None and self._syncer.error is not None:    # an earlier cycle line's fsync
            sys.stderr.write(line)
            raise self._fail(self._syncer.error)
        try:
            self._f.write(line)
            if kind == "cycle":                  # written while walking: the syncer waits for the disk
                self._f.flush()
                if self._syncer is None:
                    self._syncer = _Syncer(self._f)
                self._syncer.due.set()
            else:
                self._f.sync()
        except OSError as e:
            raise self._fail(e) from None

    def _fail(self, e: OSError) -> TelemetryError:
        self.failed = True
        self.close()
        return TelemetryError(f"telemetry {self.path} cannot be written ({e.strerror or e}): free space on "
                              "its disk or give --telemetry another path", str(self.path))

    def close(self) -> None:
        if self._syncer is not None:
            self._syncer.stop()
            self._syncer = None
        if self._f is not None:
            f, self._f = self._f, None
            try:
                f.close()            # flushes what is buffered: can fail again
            except OSError:
                pass


class _Syncer(threading.Thread):
    """fsyncs the telemetry file whenever `due` is set; stopped, it fsyncs once more. Its
    only Python is the wait and the call: the GIL is free while the disk works."""

    def __init__(self, stream: Stream):
        super().__init__(name="polypod-telemetry-sync", daemon=True)
        self.stream, self.due = stream, threading.Event()
        self.error: OSError | None = None
        self._running = True
        self.start()

    def run(self) -> None:
        normal_scheduling()
        while True:
            self.due.wait()
            self.due.clear()             # what is written after this is synced by the next pass
            if self.error is None:
                try:
                    self.stream.fsync()
                except OSError as e:
                    self.error = e
            if not self._running:
                return

    def stop(self) -> None:
        self._running = False
        self.due.set()
        self.join()


def read_telemetry(path: str) -> tuple[dict, list[dict], dict | None]:
    """(header, cycle records, summary or None) of a telemetry file; a torn last line is ignored."""
    header, cycles, summary = {}, [], None
    with open(path, encoding="utf-8") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # the line being written when the process died
            kind = rec.get("type")
            if kind == "header":
                header = rec
            elif kind == "cycle":
                cycles.append(rec)
            elif kind == "summary":
                summary = rec
    return header, cycles, summary
