"""The paper's experiments, repeated on a simulator or on the robot (`polypod
experiment NAME`, tools/cli/experiment.py, is their command line).

An experiment is a list of conditions (legs, terrain, controller, the swept value),
each walked `Setup.trials` times; `run(setup)` returns one row per condition: its
fields, `trials` (the trials measured), `cycles`, `speed_blc_mean`, `speed_blc_std`,
`gamma_mean`, `gamma_std`, `a_v_deg_mean`, and against the row's baseline (named in
`baseline`) `diff_blc` / `diff_se_blc` (the paired difference and its standard error),
`gain` (relative) and `std_ratio`. Conditions are paired: trial j of every condition
uses seed `Setup.seed + j` (on a simulator the same terrain; on the robot the j-th
repetition). Defaults follow the paper (docs/results.md).
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from polypod.lab import runner
from polypod.lab.trials import Trial, mean_std, paired_difference, terrain_name

BOARDS = {8: "centipede8", 12: "centipede12"}
SWEPT_KEYS = ("a_v_deg", "k_p_deg", "update_every_cycles", "frequency_hz", "vertical_phase_deg", "r_g")
AXIS_LABELS = {"a_v_deg": "vertical amplitude A_v (deg)", "k_p_deg": "gain K_p (deg)",
               "update_every_cycles": "A_v updated every ... gait cycles", "frequency_hz": "gait frequency (Hz)",
               "vertical_phase_deg": "vertical phase (deg)", "r_g": "rugosity R_g"}
PAPER_TRIALS = {"composite": 5, "kp-sweep": 5, "frequency": 5, "compliance": 5}
PAPER_LEGS = {"composite": (12,), "kp-sweep": (12,), "frequency": (12,), "compliance": (12,), "vertical-phase": (12,)}
# what only a simulator can walk, and why (said when asked for on the robot)
SIMULATOR_ONLY = {"compliance": "its rigid legs are a variant of the simulators' legs",
                  "model-vs-sim": "it measures the toes' slip from the simulator's ground truth"}


@dataclass
class Setup:
    """What an experiment is walked with; the command line fills it from its options."""

    name: str
    sim: str = "kinematic"            # kinematic | physics | hardware
    trials: int = 10                  # per condition
    cycles: float | None = None       # per trial (None: each experiment's own)
    legs: tuple[int, ...] = (8, 12)
    seed: int = 1                     # trial j of every condition uses seed + j
    terrain_file: str | None = None   # a measured height grid instead of the named terrains
    robot_overrides: tuple[str, ...] = ()                 # board overrides on every trial
    robot_params: tuple[tuple[str, float], ...] = ()      # simulator parameters replaced
    boards: dict = field(default_factory=lambda: dict(BOARDS))   # legs -> board name or path
    workers: int | None = None        # how the trials run: polypod.lab.runner.run_trials
    scheduler: str | None = None
    results: str | None = None
    progress: bool = True
    executor: object | None = None    # another executor (the robot's operator: trials.OnTheRobot)
    only: dict = field(default_factory=dict)              # field -> values: walk only the conditions matching
    measured: list = field(default_factory=list)          # every condition measured, with its outcomes


def defaults(name: str) -> tuple[int, tuple[int, ...]]:
    """(trials per condition, legs) of the paper's version of an experiment."""
    return PAPER_TRIALS.get(name, 10), PAPER_LEGS.get(name, (8, 12))


@dataclass
class Condition:
    fields: dict                      # what the row shows (legs, terrain, controller, swept value, ...)
    trial: dict                       # Trial keyword arguments except seed
    baseline: str | None = None       # label of the condition this one is compared with
    label: str = ""
    outcomes: list = field(default_factory=list)   # trial j's Outcome, None where it was not walked


def _terrain(setup, spec: str) -> str:
    return f"file:{setup.terrain_file}" if setup.terrain_file else spec


def cond(setup, legs, terrain, controller, cycles, baseline=None, label=None, overrides=(), rigid_legs=False, **swept):
    fields = {"legs": legs, "terrain": terrain_name(_terrain(setup, terrain)),
              "controller": controller.split(":")[0], **swept}
    lab = label or "|".join(f"{k}={v}" for k, v in fields.items()) + f"|{controller}"
    trial = dict(board=setup.boards[legs], terrain=_terrain(setup, terrain), cycles=setup.cycles or cycles,
                 controller=controller, sim=setup.sim, overrides=setup.robot_overrides + tuple(overrides),
                 sim_params=setup.robot_params, rigid_legs=rigid_legs)
    if setup.sim == "hardware":
        trial["stop_on_tracking"] = True      # a jammed joint on the robot always stops it
    return Condition(fields, trial, baseline, lab)


ONLY_KEYS = ("legs", "terrain", "controller", "condition") + SWEPT_KEYS


def parse_only(items) -> dict[str, tuple[str, ...]]:
    """`--only FIELD=VALUE[,VALUE...]` items: {field: values}, each field one a row shows."""
    out = {}
    for item in items:
        key, _, values = item.partition("=")
        if key not in ONLY_KEYS or not values.strip():
            raise ValueError(f"--only {item}: give FIELD=VALUE[,VALUE...] with FIELD one of {', '.join(ONLY_KEYS)} "
                             "(the table's columns), e.g. --only a_v_deg=20,30 --only terrain=rugose:0.17")
        out[key] = tuple(v.strip() for v in values.split(","))
    return out


def _same(value, wanted: str) -> bool:
    try:
        return float(value) == float(wanted)
    except (TypeError, ValueError):
        return str(value) == wanted


def _only(conds: list[Condition], setup) -> list[Condition]:
    """The conditions `setup.only` keeps (all when it names nothing these have); a
    kept condition whose baseline is left out is shown without the comparison."""
    kept = [c for c in conds if all(k not in c.fields or any(_same(c.fields[k], v) for v in values)
                                    for k, values in setup.only.items())]
    if conds and not kept:
        seen = {k: sorted({str(c.fields[k]) for c in conds if k in c.fields}) for k in setup.only}
        raise ValueError("--only: no condition of " + setup.name + " matches; its values: " +
                         "; ".join(f"{k} {', '.join(v)}" for k, v in seen.items() if v))
    labels = {c.label for c in kept}
    for c in kept:
        if c.baseline not in labels:
            c.baseline = None
    return kept


def measure(conds: list[Condition], setup, stage: str | None = None) -> list[dict]:
    conds = _only(conds, setup) if setup.only else conds
    trials = [Trial(seed=setup.seed + j, **c.trial) for c in conds for j in range(setup.trials)]
    outcomes = runner.run_trials(trials, workers=setup.workers, scheduler=setup.scheduler, results=setup.results,
                                 stage=stage or setup.name, progress=setup.progress, executor=setup.executor)
    by_label = {}
    for i, c in enumerate(conds):
        c.outcomes = outcomes[i * setup.trials:(i + 1) * setup.trials]
        by_label[c.label] = c
    setup.measured += conds
    rows = []
    for c in conds:
        done = [o for o in c.outcomes if o is not None]
        speeds = [o and o.speed_blc for o in c.outcomes]      # None where not walked: pairs stay aligned
        m, s = mean_std(speeds)
        g, gs = mean_std([o.gamma_mean for o in done])
        row = {**c.fields, "trials": len(done), "cycles": c.trial["cycles"], "speed_blc_mean": m,
               "speed_blc_std": s, "gamma_mean": g, "gamma_std": gs,
               "a_v_deg_mean": mean_std([o.a_v_deg_mean for o in done])[0]}
        if c.baseline:
            base = by_label[c.baseline]
            base_speeds = [o and o.speed_blc for o in base.outcomes]
            d, se = paired_difference(speeds, base_speeds)
            bm, bs = mean_std(base_speeds)
            row.update(baseline=base.label, diff_blc=d, diff_se_blc=se,
                       gain=d / bm if math.isfinite(bm) and bm > 0 else math.nan,
                       std_ratio=s / bs if bs else math.nan)
        rows.append(row)
    return rows


def run(setup: Setup) -> list[dict]:
    """The rows of experiment `setup.name`."""
    return EXPERIMENTS[setup.name](setup)


# ---------------------------------------------------------------- experiments
def av_sweep(setup):
    conds = []
    for legs in setup.legs:
        for rg in ("0", "0.17", "0.32"):
            base = None
            for a in range(0, 51, 10):
                c = cond(setup, legs, f"rugose:{rg}", f"open:{a}", 3, baseline=base, a_v_deg=a)
                base = base or c.label
                conds.append(c)
    return measure(conds, setup)


def _best_fixed_a_v(setup, legs, terrain) -> int:
    """The best fixed A_v on this terrain from a short sweep on the same seeds."""
    conds = [cond(setup, legs, terrain, f"open:{a}", 3, a_v_deg=a) for a in range(0, 51, 10)]
    rows = measure(conds, setup, f"{setup.name}, stage 1 of 2: best fixed A_v, {legs} legs")
    measured = [r for r in rows if math.isfinite(r["speed_blc_mean"])]    # on the robot, some may be skipped
    return max(measured, key=lambda r: r["speed_blc_mean"])["a_v_deg"] if measured else 0


def _controller_comparison(setup, terrain, cycles):
    conds = []
    for legs in setup.legs:
        best = _best_fixed_a_v(setup, legs, terrain)
        base = cond(setup, legs, terrain, "open:0", cycles, a_v_deg=0, condition="open loop, A_v 0")
        conds.append(base)
        conds.append(cond(setup, legs, terrain, f"open:{best}", cycles, baseline=base.label, a_v_deg=best,
                          condition="best fixed A_v", label=f"best-open|{legs}"))
        for mode in ("feedback", "model", "seek"):
            conds.append(cond(setup, legs, terrain, mode, cycles, baseline=base.label, a_v_deg=None, condition=mode))
    return measure(conds, setup, f"{setup.name}, stage 2 of 2: controllers")


def feedback(setup):
    return _controller_comparison(setup, "rugose:0.32", 7)


def composite(setup):
    return _controller_comparison(setup, "composite:0.17@30,0.32", 8)


def kp_sweep(setup):
    conds, base = [], {}
    for legs in setup.legs:
        for kp in range(0, 181, 30):
            c = cond(setup, legs, "rugose:0.32", "feedback", 5, baseline=base.get(legs), k_p_deg=kp,
                     overrides=(f"controller.k_p_deg={kp}",))
            base.setdefault(legs, c.label)
            conds.append(c)
    return measure(conds, setup)


def update_rate(setup):
    conds = []
    for legs in setup.legs:
        base = None
        for k in (1, 0.5, 2, 4):   # once per cycle first: the paper's choice is the baseline
            c = cond(setup, legs, "rugose:0.32", "feedback", 8, baseline=base, update_every_cycles=k,
                     overrides=(f"controller.update_every_cycles={k}",))
            base = base or c.label
            conds.append(c)
    return measure(conds, setup)


def frequency(setup):
    conds = []
    for legs in setup.legs:
        for a in (10, 20, 30):
            base = None
            for period in (6.0, 3.0, 1.0):
                c = cond(setup, legs, "rugose:0.17", f"open:{a}", 3, baseline=base, a_v_deg=a,
                         frequency_hz=round(1 / period, 4), overrides=(f"gait.period_s={period}",))
                base = base or c.label
                conds.append(c)
    return measure(conds, setup)


def compliance(setup):
    conds = []
    for legs in setup.legs:
        for a in range(0, 41, 10):
            c = cond(setup, legs, "rugose:0.32", f"open:{a}", 3, a_v_deg=a, legs_type="compliant")
            conds.append(c)
            conds.append(cond(setup, legs, "rugose:0.32", f"open:{a}", 3, baseline=c.label, a_v_deg=a,
                              legs_type="rigid", rigid_legs=True))
    return measure(conds, setup)


def vertical_phase(setup):
    conds = []
    for legs in setup.legs:
        for rg in ("0", "0.32"):
            base = None
            for ph in range(0, 316, 45):
                c = cond(setup, legs, f"rugose:{rg}", "open:20", 3, baseline=base, a_v_deg=20,
                         vertical_phase_deg=ph, overrides=(f"gait.vertical_phase_deg={ph}",))
                base = base or c.label
                conds.append(c)
    return measure(conds, setup)


def measured_slip(board, seed: int = 1, cycles: int = 4):
    """The slip-angle distribution and v_open measured on the kinematic simulator's
    flat ground at A_v = 0, as the paper measured its robot's by motion capture: the
    toes' ground-truth positions while touching, after one cycle to reach steady state."""
    from polypod.firmware.controllers import make_controller
    from polypod.lab.speed_model import slip_angles_from_trajectories, slip_distribution
    from polypod.firmware.runtime import Firmware, Hooks
    from polypod.sim.kinematic import KinematicSim

    hal = KinematicSim(board, terrain="flat", seed=seed)
    t_steady = board.loop.ramp_s + board.gait.period_s
    xy, touching = [], []

    def record(t_s, stance, reading, goals):   # the runtime's probe: every walking tick
        if hal.clock.now_s() >= t_steady:
            tr = hal.truth()
            xy.append([(x, y) for x, y, _ in tr.toe_m])
            touching.append(tr.toe_touching)
    res = Firmware(board, hal, make_controller(board, "open:0"), log=_quiet(), hooks=Hooks(probe=record)).run(cycles)
    angles = slip_angles_from_trajectories(xy, 0.0, touching)   # the initial heading is +x
    beta, pr = slip_distribution(angles)
    steady = [c["displacement_bl"] for c in res.cycles[1:]]
    v_open_m_s = sum(steady) / len(steady) * board.body_length_m / board.gait.period_s
    return beta, pr, v_open_m_s


def _quiet():
    import logging
    log = logging.getLogger("polypod.experiment")
    log.setLevel(logging.ERROR)
    return log


def model_vs_sim(setup):
    """Model 2's gamma against the simulated one over R_g x A_v, and the share of simulated
    (gamma, v/v_open) cycle points inside Model 1's band (slip angles and v_open measured
    on the simulator's flat ground, k from the geometry and that v_open)."""
    import numpy as np

    from polypod import boards
    from polypod.firmware.contact_model import ContactModel
    from polypod.lab.speed_model import k_from_geometry, speed_band
    conds = []
    grid_rg = (0.0, 0.08, 0.17, 0.25, 0.32)
    for legs in setup.legs:
        for rg in grid_rg:
            for a in range(0, 51, 10):
                conds.append(cond(setup, legs, f"rugose:{rg:g}", f"open:{a}", 3, a_v_deg=a, r_g=rg))
    rows = measure(conds, setup)
    for legs in setup.legs:
        board = boards.load_board(setup.boards[legs], setup.robot_overrides)
        model = ContactModel(board)
        beta, pr, v_open_m_s = measured_slip(board, setup.seed)
        k = k_from_geometry(board, v_open_m_s)
        mine = [(c, r) for c, r in zip(conds, rows) if r["legs"] == legs]
        v_open = next(r["speed_blc_mean"] for c, r in mine if r["r_g"] == 0 and r["a_v_deg"] == 0)
        for c, r in mine:
            r["gamma_model"] = float(model.gamma(r["r_g"], math.radians(r["a_v_deg"])))
            pts = [(g, v / v_open) for o in c.outcomes for g, v, _ in o.cycle_points
                   if g is not None and v is not None and v_open > 0]
            if pts:
                band = speed_band(beta, pr, np.array([p[0] for p in pts]), k)
                inside = [lo - 1e-9 <= v <= hi + 1e-9 for (_, v), lo, hi in zip(pts, band.speed_low, band.speed_high)]
                r["inside_band_share"] = sum(inside) / len(inside)
            else:
                r["inside_band_share"] = math.nan
            r["k"] = k
    return rows


EXPERIMENTS = {
    "av-sweep": av_sweep, "feedback": feedback, "composite": composite, "kp-sweep": kp_sweep,
    "update-rate": update_rate, "frequency": frequency, "compliance": compliance,
    "vertical-phase": vertical_phase, "model-vs-sim": model_vs_sim,
}


# ---------------------------------------------------------------- output
PER_CENT = ("gain",)      # fractions in the rows, per cent in the table (as the README quotes them)


def format_table(rows: list[dict]) -> str:
    """The rows as a table: gains in per cent, '-' where there is no value (the baseline
    row itself; a std ratio against a baseline that does not vary, as on flat ground)."""
    if not rows:
        return "(no rows)"
    keys = [k for k in rows[0] if k not in ("baseline", "cycles", "gamma_std")]
    for r in rows:
        keys += [k for k in r if k not in keys and k not in ("baseline", "cycles", "gamma_std")]

    def fmt(k, v):
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "-"
        if k in PER_CENT:
            return f"{100 * v:+.0f} %"
        if isinstance(v, float):
            return f"{v:.3f}"
        return str(v)
    cols = [[k + ("_pct" if k in PER_CENT else "")] + [fmt(k, r.get(k)) for r in rows] for k in keys]
    widths = [max(len(x) for x in col) for col in cols]
    lines = ["  ".join(col[i].rjust(w) for col, w in zip(cols, widths)) for i in range(len(rows) + 1)]
    return "\n".join(lines)


def plot(rows: list[dict], name: str, path: str) -> None:
    try:
        import matplotlib
    except ModuleNotFoundError:
        from polypod import install_hint
        raise ValueError(f"--plot needs matplotlib: {install_hint('plot')}") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    swept = next((k for k in SWEPT_KEYS if any(r.get(k) is not None for r in rows) and
                  len({r.get(k) for r in rows}) > 1), None)
    fig, (ax, ax_g) = plt.subplots(1, 2, figsize=(11, 4.5))
    trials = rows[0].get("trials", "?")
    panels = ((ax, "speed_blc", "speed (body lengths a cycle)"), (ax_g, "gamma", "contact ratio gamma"))
    if swept:
        def follows_swept(k):   # e.g. controller open:A in an A_v sweep: one line, not one per point
            pairs = {(r[swept], r.get(k)) for r in rows}
            return len(pairs) == len({s for s, _ in pairs}) == len({v for _, v in pairs})
        fields = [k for k in ("legs", "terrain", "controller", "legs_type", "a_v_deg", "r_g")
                  if k != swept and any(k in r for r in rows) and not follows_swept(k)]
        groups: dict[tuple, list[dict]] = {}
        for r in rows:
            key = tuple((k, r[k]) for k in fields if k in r)
            groups.setdefault(key, []).append(r)
        for a, field, _ in panels:
            for key, rs in groups.items():
                a.errorbar([r[swept] for r in rs], [r[f"{field}_mean"] for r in rs],
                           yerr=[r[f"{field}_std"] for r in rs], marker="o", capsize=3,
                           label=", ".join(f"{k} {v}" for k, v in key))
            a.set_xlabel(AXIS_LABELS.get(swept, swept))
    else:
        labels = [f"{r['legs']} legs {r['controller']}" + (f" {r['a_v_deg']}" if r.get("a_v_deg") is not None else "")
                  for r in rows]
        for a, field, _ in panels:
            a.bar(range(len(rows)), [r[f"{field}_mean"] for r in rows], yerr=[r[f"{field}_std"] for r in rows],
                  capsize=3)
            a.set_xticks(range(len(rows)), labels, rotation=30, ha="right", fontsize=8)
    for a, _, label in panels:
        a.set_ylabel(label)
    ax_g.set_ylim(0, 1.05)
    fig.suptitle(f"polypod experiment {name}: mean over {trials} trials, error bars one standard deviation (SD)")
    if swept:
        ax_g.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    fig.tight_layout()
    fig.savefig(sys.stdout.buffer if path == "-" else path, dpi=120, format="png")
    plt.close(fig)


def robot_spec(spec: str) -> tuple[str, int | None]:
    """(path, robot number or None) of --robot PATH[:N]."""
    head, sep, tail = spec.rpartition(":")
    return (head, int(tail)) if sep and tail.isascii() and tail.isdigit() else (spec, None)


def load_robot(spec: str, sim: str) -> tuple[tuple[str, ...], tuple[tuple[str, float], ...]]:
    """(board overrides, physics parameter changes) of a robot ranked in an identify.json
    (`polypod identify --out DIR`): PATH takes its best-ranked robot, PATH:N robot N. The
    overrides are the module's design, so they apply to the 8- and the 12-legged board alike.
    Anything else in the file than identify writes is one line naming it."""
    from polypod.sim.physics_params import DEFAULT
    path, number = robot_spec(spec)

    def bad(why: str) -> ValueError:
        return ValueError(f"--robot {path}: {why}; give DIR/identify.json of `polypod identify --out DIR`")
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as e:
        raise bad(f"cannot read it ({e.strerror or e})") from None
    except ValueError as e:
        raise bad(f"not JSON ({e})") from None
    except RecursionError:
        raise bad("nested too deeply to be an identify.json") from None
    ranked = data.get("ranked") if isinstance(data, dict) else None
    if not (isinstance(ranked, list) and all(isinstance(r, dict) for r in ranked)):
        raise bad("not an identify.json with ranked robots")
    entry = ranked[0] if number is None and ranked else next((r for r in ranked if r.get("robot") == number), None)
    if entry is None:
        raise ValueError(f"--robot {spec}: no such robot; {path} ranks robots "
                         + ", ".join(str(r.get("robot")) for r in ranked))
    land = entry.get("landings")
    overrides = land.get("overrides") if isinstance(land, dict) else None
    params = land.get("physics_params") if isinstance(land, dict) else None
    if not (isinstance(overrides, list) and all(isinstance(o, str) for o in overrides)
            and isinstance(params, dict) and all(isinstance(getattr(DEFAULT, k, None), float)
                                                 and isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 and math.isfinite(v) for k, v in params.items())):
        raise bad(f"robot {str(entry.get('robot'))[:20]} has no landings as identify writes them (overrides: "
                  "KEY=VALUE strings; physics_params: PhysicsParams fields -> numbers)")
    if params and sim != "physics":
        raise ValueError(f"--robot {spec}: its simulator parameters are the physics simulator's; add --sim physics")
    return tuple(overrides), tuple(sorted((k, float(v)) for k, v in params.items()))



def targets(setup: Setup, source: str) -> str:
    """The open-loop results of an av-sweep as a targets file of `polypod identify`: per
    terrain the speed and gamma gains at A_v 20 and 40 deg over A_v 0, gamma at A_v 0 and
    its change from flat ground (identify's A_v grid and statistics, over the repetitions
    walked at all three A_v). Each tolerance is the larger of identify's own (25 % of the
    value, at least 0.02) and two standard errors of the measurement."""
    from polypod.lab import identify, sample_study
    a_vs = sample_study.A_V_DEG
    rows: dict[str, list[dict]] = {}
    for c in setup.measured:
        if c.fields.get("a_v_deg") is None or not c.trial["controller"].startswith("open:"):
            continue
        for o in c.outcomes:
            if o is not None:
                rows.setdefault(c.fields["terrain"], []).append(
                    {"a_v_deg": float(c.fields["a_v_deg"]), "seed": o.trial.seed, "speed_blc": o.speed_blc,
                     "gamma": o.gamma_mean})
    stats = {t: sample_study.terrain_stats(rs, a_vs) for t, rs in rows.items()}
    obs = identify.observe(stats, list(stats), a_vs, source=source)
    if not obs:
        raise ValueError("--targets: no repetition was walked at A_v 0, 20 and 40 deg on one terrain; walk those "
                         "trials first (run again with the same --results)")
    for o in obs:
        se = identify.statistic(stats, o)[1]
        if math.isfinite(se):
            o["tolerance"] = max(o["tolerance"], 2 * se)
    header = (f"Targets for `polypod identify`, measured by `polypod experiment {setup.name}` ({source}).\n"
              "Tolerances: the larger of 25 % of the value (at least 0.02) and two standard errors of the "
              "measurement.")
    return identify.format_targets(obs, header)
