"""Telemetry: a header line, then one JSON line per gait cycle, then a summary.

Each line is flushed and fsynced when written, so a crash (even SIGKILL or a power
cut after the write) loses at most the running cycle. The cycle line is `CycleRecord`
below; docs/telemetry.md describes every line and key.
A line that cannot be written (disk full, file size limit, I/O error) is a fault
(`TelemetryError`: the firmware stops safely, exit 3); the lines after it, the
summary among them, go to stderr so they are not lost.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass

from polypod.boards.files import Stream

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

    def write(self, kind: str, record: dict) -> None:
        if self.publisher is not None:
            self.publisher.send(kind, record)
        if self._f is None and not self.failed:
            return
        line = json.dumps(_clean({"type": kind, **record}), separators=(",", ":")) + "\n"
        if self.failed:
            sys.stderr.write(line)
            return
        try:
            self._f.write(line)
            self._f.sync()
        except OSError as e:
            self.failed = True
            self._close_quietly()
            raise TelemetryError(f"telemetry {self.path} cannot be written ({e.strerror or e}): free space on "
                                 "its disk or give --telemetry another path", str(self.path)) from None

    def _close_quietly(self) -> None:
        try:
            self._f.close()          # flushes what is buffered: can fail again
        except OSError:
            pass
        self._f = None

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                pass
            self._f = None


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
