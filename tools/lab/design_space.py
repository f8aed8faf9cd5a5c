"""The design space of a robot: the physical quantities the paper does not publish,
each with a range and its source (`design_space.toml` beside this file), where each
lands in a trial, which combinations are buildable, and quasi-random draws over it.

    space = load_space()                       # or load_space("my_space.toml")
    robots = draw(space, 16, seed=0)           # [{name: value}], Sobol, reproducible
    reason = infeasible(space, robots[0])      # "" when buildable
    overrides, sim_params = landings(space, robots[0], "physics")   # for a Trial

A value lands as a board override ("board:geometry.h_l_m" -> `geometry.h_l_m=...`),
a simulator parameter ("physics:toe_friction"; in the kinematic simulator the field
its `kinematic` key names, or nowhere), or, for the toe's contact threshold
("counts:threshold"), as the equivalent full-load fraction: both simulators read a
toe's counts linearly in its load, c = S - (S - G) load / (F W), so contact
(c < t) happens above the load F W (S - t) / (S - G). A threshold t with full-load
fraction F is therefore exactly the board's threshold t0 with F' = F (S - t) / (S - t0)
(up to the counts noise, 1.5 counts), which keeps the trial a board plus simulator
parameters, and the firmware's threshold the calibration's.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

SPACE_PATH = Path(__file__).resolve().parent / "design_space.toml"
KINDS = ("board", "physics", "counts")
# the full-load field and suspended-counts field of each simulator's parameters
_TOE_FULL_LOAD = {"physics": "toe_full_load_frac", "kinematic": "toe_full_load_fraction"}


class DesignSpaceError(ValueError):
    """A design-space or targets file is wrong; str() is one line naming file, key and fix."""


@dataclass(frozen=True)
class Param:
    name: str
    lo: float
    hi: float
    kind: str          # board | physics | counts
    target: str        # "geometry.h_l_m", a PhysicsParams field, or "threshold"
    kinematic: str     # KinematicParams field ("" = none)
    log: bool
    source: str
    default: float     # the shipped value (board file or simulator parameters)


@dataclass(frozen=True)
class Space:
    path: str
    board: str
    params: tuple[Param, ...]
    tip_height_m: tuple[float, float]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self) -> dict[str, float]:
        return {p.name: p.default for p in self.params}


def _board_value(board: str, key: str, path: str, where: str) -> float:
    from polypod.boards import resolve
    from polypod.boards.schema import SCHEMA
    section, _, k = key.partition(".")
    if section not in SCHEMA or k not in SCHEMA[section]:
        raise DesignSpaceError(f"{path}: {where}: board:{key} is not a board key; use SECTION.KEY of a board file "
                               "(e.g. board:geometry.h_l_m)")
    raw = tomllib.loads(resolve(board).read_text())
    v = raw.get(section, {}).get(k, SCHEMA[section][k][1])
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        raise DesignSpaceError(f"{path}: {where}: board:{key} has no number in board {board}; give a numeric key")
    return float(v)


def load_space(path: str | Path | None = None, board: str | None = None) -> Space:
    """Read and check a design-space file (default: the shipped one); `board` replaces [space] board."""
    from polypod.boards import BoardError, load_board
    from polypod.boards.schema import parse_toml
    from polypod.sim.kinematic import KinematicParams
    from polypod.sim.physics_params import PhysicsParams
    path = Path(path) if path else SPACE_PATH
    try:
        raw = parse_toml(path.read_text(encoding="utf-8"), str(path), DesignSpaceError)
    except UnicodeDecodeError as e:
        raise DesignSpaceError(f"{path}: not valid TOML: {e}") from None

    def fail(key: str, msg: str) -> DesignSpaceError:
        return DesignSpaceError(f"{path}: {key}: {msg}")

    for k in raw:
        if k not in ("space", "constraints", "param"):
            raise fail(k, "unknown section; allowed: space, constraints, param")
    board = board or raw.get("space", {}).get("board", "centipede12")
    try:
        b = load_board(board)
    except BoardError as e:
        raise fail("space.board", str(e)) from None
    tip = raw.get("constraints", {}).get("tip_height_at_max_pitch_m", [0.0, math.inf])
    if not (isinstance(tip, list) and len(tip) == 2 and all(isinstance(v, (int, float)) for v in tip) and tip[0] < tip[1]):
        raise fail("constraints.tip_height_at_max_pitch_m", "must be [lo, hi] in metres with lo < hi")
    phys, kin = PhysicsParams(), KinematicParams()
    params = []
    entries = raw.get("param", {})
    if not entries:
        raise fail("param", "no [param.NAME] tables; add at least one")
    for name, e in entries.items():
        key = f"param.{name}"
        if not isinstance(e, dict):
            raise fail(key, "must be a table with lo, hi, lands, source")
        for k in e:
            if k not in ("lo", "hi", "lands", "kinematic", "scale", "source"):
                raise fail(f"{key}.{k}", "unknown key; allowed: lo, hi, lands, kinematic, scale, source")
        for k in ("lo", "hi", "lands", "source"):
            if k not in e:
                raise fail(f"{key}.{k}", "missing; every range needs lo, hi, where it lands and its source")
        lo, hi = e["lo"], e["hi"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (lo, hi)) or not lo < hi:
            raise fail(key, f"lo = {lo!r}, hi = {hi!r}: give numbers with lo < hi")
        if not isinstance(e["source"], str) or len(e["source"].strip()) < 10:
            raise fail(f"{key}.source", "say where the range comes from (a datasheet, the paper, a measurement)")
        scale = e.get("scale", "linear")
        if scale not in ("linear", "log") or (scale == "log" and lo <= 0):
            raise fail(f"{key}.scale", "use \"linear\", or \"log\" with lo > 0")
        kind, _, target = str(e["lands"]).partition(":")
        if kind not in KINDS or not target:
            raise fail(f"{key}.lands", f"{e['lands']!r}: use board:SECTION.KEY, physics:FIELD or counts:threshold")
        kfield = e.get("kinematic", "")
        if kind == "board":
            default = _board_value(board, target, str(path), f"{key}.lands")
        elif kind == "physics":
            if not hasattr(phys, target) or not isinstance(getattr(phys, target), (int, float)):
                raise fail(f"{key}.lands", f"PhysicsParams has no numeric field {target!r}; see sim_hal/physics_params.py")
            default = float(getattr(phys, target))
            if kfield and not isinstance(getattr(kin, kfield, None), (int, float)):
                raise fail(f"{key}.kinematic", f"KinematicParams has no numeric field {kfield!r}; see sim_hal/kinematic.py")
        else:
            if target != "threshold":
                raise fail(f"{key}.lands", "the only counts landing is counts:threshold")
            default = float(b.legs[0].threshold_counts)
        if not lo <= default <= hi:
            raise fail(key, f"the shipped value {default:g} lies outside [{lo:g}, {hi:g}]; widen the range or fix the value")
        params.append(Param(name, float(lo), float(hi), kind, target, kfield, scale == "log", e["source"].strip(), default))
    counts = [p for p in params if p.kind == "counts"]
    if counts and len({leg.threshold_counts for leg in b.legs}) != 1:
        raise fail(f"param.{counts[0].name}", f"board {board} has per-leg thresholds; a counts:threshold range needs one")
    return Space(str(path), board, tuple(params), (float(tip[0]), float(tip[1])))


def _fmt(v: float) -> float:
    return float(f"{v:.6g}")


def from_unit(space: Space, u) -> dict[str, float]:
    """A robot from a point of the unit cube (one coordinate per parameter, in order)."""
    out = {}
    for p, x in zip(space.params, u):
        v = math.exp(math.log(p.lo) + x * (math.log(p.hi) - math.log(p.lo))) if p.log else p.lo + x * (p.hi - p.lo)
        out[p.name] = _fmt(v)
    return out


def to_unit(space: Space, robot: dict[str, float]) -> list[float]:
    """The inverse of `from_unit`: each parameter as a fraction of its range."""
    out = []
    for p in space.params:
        v = robot[p.name]
        out.append((math.log(v / p.lo) / math.log(p.hi / p.lo)) if p.log else (v - p.lo) / (p.hi - p.lo))
    return out


def draw(space: Space, n: int, seed: int = 0) -> list[dict[str, float]]:
    """n robots, a scrambled Sobol sequence over the space (scipy), the same for the same seed."""
    try:
        from scipy.stats import qmc
    except ImportError:
        from polypod import install_hint
        raise ValueError(f"sampling the design space needs scipy: {install_hint('study')}") from None
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # Sobol's balance note for n not a power of 2
        u = qmc.Sobol(len(space.params), scramble=True, seed=seed).random(n)
    return [from_unit(space, row) for row in u]


def landings(space: Space, robot: dict[str, float], sim: str) -> tuple[tuple[str, ...], tuple[tuple[str, float], ...]]:
    """(board overrides, simulator parameter changes) of a robot for `sim` (physics | kinematic)."""
    over, changes = [], {}
    for p in space.params:
        v = robot.get(p.name, p.default)
        if p.kind == "board":
            over.append(f"{p.target}={v!r}")
        elif p.kind == "physics":
            field = p.target if sim == "physics" else p.kinematic
            if field:
                changes[field] = v
    counts = [p for p in space.params if p.kind == "counts"]
    if counts:
        from polypod.boards import load_board
        from polypod.lab.trials import sim_params_class
        full = _TOE_FULL_LOAD[sim]
        base = sim_params_class(sim)()
        s = load_board(space.board).sensors.model.unloaded_counts     # a toe in the air
        t, t0 = robot.get(counts[0].name, counts[0].default), counts[0].default
        changes[full] = _fmt(changes.get(full, getattr(base, full)) * (s - t) / (s - t0))
    return tuple(over), tuple(sorted(changes.items()))


def infeasible(space: Space, robot: dict[str, float]) -> str:
    """Why a robot cannot be built or contradicts the paper's stated sizes ("" when it is fine)."""
    from polypod.boards import BoardError, load_board
    from polypod.sim.mjcf import STANCE_ANGLE_RAD, derive
    from polypod.sim.physics_params import PhysicsParams
    over, changes = landings(space, robot, "physics")
    try:
        board = load_board(space.board, over)
        params = replace(PhysicsParams(), **dict(changes))
        d = derive(board, params)
    except (BoardError, ValueError) as e:
        return str(e).split(": ", 1)[-1]
    g = board.geometry
    if g.d_l_m >= g.segment_length_m:
        return f"d_l {g.d_l_m:g} m puts the leg pivot behind its segment ({g.segment_length_m:g} m)"
    z = d.leg_length_m * math.sin(STANCE_ANGLE_RAD)
    if z + g.h_l_m > d.leg_length_m:
        return f"h_l {g.h_l_m:g} m asks more reach than a {d.leg_length_m:g} m leg has"
    lo, hi = space.tip_height_m
    if not lo <= d.tip_height_at_max_pitch_m <= hi:
        return (f"tip {d.tip_height_at_max_pitch_m:.3f} m above the ground at full pitch, outside "
                f"[{lo:g}, {hi:g}] (paper: 7 cm)")
    return ""


def distance(space: Space, a: dict[str, float], b: dict[str, float]) -> float:
    """Euclidean distance in the unit cube (each parameter as a fraction of its range)."""
    return math.dist(to_unit(space, a), to_unit(space, b))
