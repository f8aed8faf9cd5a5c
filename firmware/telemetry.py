"""Telemetry: a header line, then one JSON line per gait cycle, then a summary.

Each line is flushed and fsynced when written, so a crash (even SIGKILL or a power
cut after the write) loses at most the running cycle. Schema: README, "Telemetry".
"""
from __future__ import annotations

import json
import math
import os

SCHEMA_VERSION = 1


def _clean(v):
    """JSON has no NaN/inf: they become null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


class Telemetry:
    """`publisher` (firmware/publish.py), if given, gets every record too: the live page."""

    def __init__(self, path: str | None, publisher=None):
        self.path = path
        self.publisher = publisher
        self._f = open(path, "w", encoding="utf-8") if path else None

    def write(self, kind: str, record: dict) -> None:
        if self.publisher is not None:
            self.publisher.send(kind, record)
        if self._f is None:
            return
        self._f.write(json.dumps(_clean({"type": kind, **record}), separators=(",", ":")) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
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
