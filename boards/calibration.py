"""The calibration file beside each board: its format, its one validator, reading and writing.

`NAME.calibration.toml` next to `NAME.toml` holds what `polypod calibrate` measured
on one robot: an offset per joint (`[offsets_deg]`, servo = centre + orientation x
(joint + offset)), a contact threshold per leg (`[thresholds_counts]`) and `[meta]`
(when and by what). `check_calibration` is the one validator: the loader, the
calibrate steps (before they write) and `doctor` all go through it. Writes are
atomic (`boards.files`). Standard library only.
"""
from __future__ import annotations

import os
import tomllib
from datetime import datetime, timezone
from pathlib import Path

from polypod.boards.config import BoardError, check_writable
from polypod.boards.files import write_atomic
from polypod.boards.schema import Reader, parse_toml
from polypod.boards.sensors import DEFAULT_SENSOR, SENSORS

SECTIONS = ("offsets_deg", "thresholds_counts", "meta")
MAX_OFFSET_DEG = 30.0               # a joint offset is within +-30 degrees of the servo's centre
DEFAULT_THRESHOLD_COUNTS = SENSORS[DEFAULT_SENSOR].default_threshold_counts   # the MPR121's: the paper's 50


def calibration_path_for(board_path: Path) -> Path:
    return Path(board_path).with_name(Path(board_path).stem + ".calibration.toml")


def parse_calibration(path: Path) -> tuple[dict, bytes]:
    """(table, bytes) of a calibration file; ({}, b"") when there is none. Something at
    its path that is not a readable file (a directory, a dangling link) is an error
    naming it: silently walking uncalibrated is worse."""
    path = Path(path)
    if not os.path.lexists(path):
        return {}, b""
    if not path.is_file():
        what = "a link to nothing" if path.is_symlink() and not path.exists() else \
            "a directory" if path.is_dir() else "not a regular file"
        raise BoardError(f"{path}: the calibration file is {what}: remove it (then run polypod calibrate) "
                         "or put the calibration file there")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise BoardError(f"{path}: cannot read the calibration file ({e.strerror or e}): check its "
                         "permissions (sudo?)") from None
    try:
        return parse_toml(data.decode("utf-8"), str(path)), data
    except UnicodeDecodeError as e:
        raise BoardError(f"{path}: not valid TOML: {e}") from None


def check_calibration(cal: dict, path: str, joint_names, leg_names,
                      sensor=SENSORS[DEFAULT_SENSOR]) -> tuple[dict[str, float], dict[str, int]]:
    """Validate a calibration table against a board's joints and legs (and its toe sensor).

    Returns (offset in degrees per joint, threshold in counts per leg), every joint
    and leg present (0 deg and the sensor's default threshold where the file has none)."""
    r = Reader(path)
    for k in cal:
        if k not in SECTIONS:
            raise r.fail(k, "unknown section; allowed: " + ", ".join(SECTIONS))
    offsets = r.table(cal.get("offsets_deg", {}), "offsets_deg")
    thresholds = r.table(cal.get("thresholds_counts", {}), "thresholds_counts")
    for k, v in r.table(cal.get("meta", {}), "meta").items():
        if isinstance(v, str):                            # shown by doctor: one printable line
            r.value(v, str, f"meta.{k}", "a string")
    joint_names, leg_names = list(joint_names), list(leg_names)
    for k in offsets:
        if k not in joint_names:
            raise r.fail(f"offsets_deg.{k}", f"the board has no joint {k}; joints are " + span(joint_names))
    for k in thresholds:
        if k not in leg_names:
            raise r.fail(f"thresholds_counts.{k}", "the board has no leg " + k + "; legs are " + span(leg_names))
    out_offsets, out_thresholds = {}, {}
    for name in joint_names:
        off = r.value(offsets.get(name, 0.0), float, f"offsets_deg.{name}", "an angle in degrees")
        if abs(off) > MAX_OFFSET_DEG:
            raise r.fail(f"offsets_deg.{name}", f"{off:g} is too large; an offset is within +-{MAX_OFFSET_DEG:g} "
                         "degrees (re-run polypod calibrate zero)")
        out_offsets[name] = off
    for name in leg_names:
        th = r.value(thresholds.get(name, sensor.default_threshold_counts), int, f"thresholds_counts.{name}",
                     "an integer count")
        if not 0 < th <= sensor.counts_max:
            raise r.fail(f"thresholds_counts.{name}", f"{th} is not allowed; use 1..{sensor.counts_max} counts "
                         f"(the {sensor.name} reads 0..{sensor.counts_max})")
        out_thresholds[name] = th
    return out_offsets, out_thresholds


def span(names: list[str]) -> str:
    return f"{names[0]}..{names[-1]}" if len(names) > 6 else ", ".join(names)


def format_calibration(offsets_deg: dict[str, float], thresholds_counts: dict[str, int], meta: dict[str, str],
                       contact_below: bool = True) -> str:
    """The calibration file's text (format: docs/boards.md, "Calibration file")."""
    lines = ["# polypod calibration file: written by `polypod calibrate`; safe to edit by hand.", "", "[meta]"]
    lines += [f'{k} = "{v}"' for k, v in sorted(meta.items())]
    lines += ["", "[offsets_deg]  # servo angle = centre + orientation x (joint angle + offset)"]
    lines += [f"{k} = {v:.3f}" for k, v in offsets_deg.items()]
    lines += ["", "[thresholds_counts]  # counts " + ("below" if contact_below else "above") + " this are contact"]
    lines += [f"{k} = {int(v)}" for k, v in thresholds_counts.items()]
    return "\n".join(lines) + "\n"


def read_calibration(board) -> tuple[dict, dict, dict]:
    """(offsets_deg, thresholds_counts, meta) as the board's calibration file has them
    (only the entries it has); empty without a file."""
    if not board.calibration_path:
        return {}, {}, {}
    raw, _ = parse_calibration(Path(board.calibration_path))
    return dict(raw.get("offsets_deg", {})), dict(raw.get("thresholds_counts", {})), dict(raw.get("meta", {}))


def write_calibration(board, offsets_deg: dict | None = None, thresholds_counts: dict | None = None,
                      step: str = "", tool: str = "polypod calibrate") -> Path:
    """Merge new results into the board's calibration file, validate, write atomically.

    `step` names the meta key that gets the time (e.g. "zeroed"). A file the loader
    would refuse is never written: it would stop the robot."""
    check_writable(board)
    offsets, th, meta = read_calibration(board)
    offsets.update(offsets_deg or {})
    th.update(thresholds_counts or {})
    # board order, so the file reads head to tail
    offsets = {j.name: float(offsets[j.name]) for j in board.joints if j.name in offsets}
    th = {leg.name: int(th[leg.name]) for leg in board.legs if leg.name in th}
    meta.update({"board": board.name, "tool": tool})
    if step:
        meta[step] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    sensor = board.sensors.model
    text = format_calibration(offsets, th, {k: str(v) for k, v in meta.items()}, sensor.contact_below)
    path = calibration_path_for(Path(board.path))
    check_calibration(tomllib.loads(text), str(path), board.joint_names, board.leg_names, sensor)
    try:
        write_atomic(path, text)
    except OSError as e:
        raise BoardError(f"{path}: could not write the calibration ({e.strerror or e}); the old file is "
                         "unchanged: check the folder is writable (sudo?) and run the step again") from None
    return path
