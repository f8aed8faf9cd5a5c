"""`polypod identify [TARGETS.toml]` and `polypod sim-study sample N`: the design-space
study and the identification of a robot from observations (polypod.lab.design_space,
polypod.lab.sample_study, polypod.lab.identify).

identify draws robots over the design space, walks them open loop (successive
halving toward the targets) on the terrains the targets name and reports the
consistent robots and the consistent one nearest the shipped values. With `--from
DIR` it judges the trial rows of an earlier `sim-study sample ... --out DIR`
instead of walking; `--results PATH` lets either resume (trials already in the file
are not walked again). Default targets: the paper's open-loop results
(polypod/lab/targets/paper_open_loop.toml).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


MAX_ROBOTS = 100_000


def add_sample_arguments(p) -> None:
    """The options of the design-space study (shared by sim-study sample and identify)."""
    from polypod.cli.common import number
    p.add_argument("--space", default=None, metavar="TOML",
                   help="design-space file (default: the shipped polypod/lab/design_space.toml)")
    p.add_argument("--params", default=None, metavar="NAMES",
                   help="draw only these parameters of the space, comma-separated names or a landing kind "
                        "(board, physics, counts; e.g. physics: what a ruler and a scale cannot measure); the "
                        "others stay at their shipped values")
    p.add_argument("--seed", type=number(0, 2**31, integer=True), default=0,
                   help="seed of the quasi-random draw of robots, 0..2147483648 (default 0)")
    p.add_argument("--sim", choices=("physics", "kinematic"), default="physics", help="simulator (default physics)")
    p.add_argument("--rounds", type=number(0, 10, integer=True), default=1,
                   help="successive-halving rounds after the screen, 0..10: each keeps half, doubles the seeds "
                        "(default 1)")
    p.add_argument("--with-default", action="store_true",
                   help="walk the shipped robot too, as robot 0 (the drawn ones follow)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write trials.jsonl, robots.json, deciders.json and PNG figures here")


def restrict(space, names: str | None):
    """The space with only the parameters `--params` names (all when None)."""
    import dataclasses
    if not names:
        return space
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    kinds = {p.kind for p in space.params}
    unknown = [n for n in wanted if n not in space.names and n not in kinds]
    if unknown or not wanted:
        raise ValueError(f"--params {names}: {', '.join(unknown) or 'nothing'} is neither a parameter of "
                         f"{space.path} ({', '.join(space.names)}) nor a kind ({', '.join(sorted(kinds))})")
    return dataclasses.replace(space, params=tuple(p for p in space.params if p.name in wanted or p.kind in wanted))


def _robots(space, args) -> list[dict]:
    from polypod.lab.design_space import draw
    return ([space.defaults()] if args.with_default else []) + draw(space, args.sample, args.seed)


def _runner(args):
    from polypod.lab.runner import run_trials
    progress = not getattr(args, "quiet", False)

    def run(trials, stage):
        return run_trials(trials, workers=args.workers, scheduler=args.scheduler, results=args.results,
                          stage=stage, progress=progress)
    return run


def _check(args) -> int:
    if args.sim == "physics":
        try:
            import mujoco  # noqa: F401
        except ImportError:
            from polypod import install_hint
            print(f"polypod: error: the physics simulator needs MuJoCo: {install_hint('physics')} "
                  "(or --sim kinematic)", file=sys.stderr)
            return 2
    return 0


def refuse_clashes(args, outputs: tuple[str, ...]) -> None:
    """Before anything is read or walked: no output (--results, the files written into --out)
    is an input (the board, the design space, the targets, --from's files) or another output,
    and none is inside the installed package."""
    from polypod.cli.common import board_files, refuse_overwrite
    from polypod.lab.design_space import SPACE_PATH
    inputs = {"design-space file": args.space or str(SPACE_PATH), **board_files(args.board)}
    if getattr(args, "targets", None):
        inputs["targets file"] = args.targets
    if getattr(args, "from_dir", None):
        inputs.update({f"--from {name}": str(Path(args.from_dir) / name) for name in ("trials.jsonl", "robots.json")})
    out = [("--results", args.results)]
    if args.out:
        out += [("--out", args.out)] + [("--out", str(Path(args.out) / name)) for name in outputs]
    refuse_overwrite(out, inputs, folders={args.out}, force=args.force)


def sample_handler(args) -> int:
    """sim-study sample N."""
    from polypod.lab import sample_study
    from polypod.lab.design_space import load_space
    refuse_clashes(args, sample_study.OUTPUT_FILES)
    if _check(args):
        return 2
    space = restrict(load_space(args.space, board=args.board), args.params)
    robots = _robots(space, args)
    a_vs = tuple(float(x) for x in args.a_v.split(",")) if args.a_v else sample_study.A_V_DEG
    if len(a_vs) < 2 or a_vs[0] != 0.0 or sorted(set(a_vs)) != list(a_vs):
        print(f"polypod: error: --a-v {args.a_v}: give increasing angles from 0, e.g. 0,20,40", file=sys.stderr)
        return 2
    st = sample_study.study(space, robots, _runner(args), seeds=args.seeds, cycles=args.cycles, sim=args.sim,
                            rounds=args.rounds, a_vs=a_vs)
    for line in sample_study.report(st):
        print(line)
    if args.out:
        for p in sample_study.write(st, args.out):
            print(f"# wrote {p}")
    return 0


def _from_dir(d: Path, space) -> dict:
    from polypod.lab.sample_study import summarise
    fix = "give the --out DIR of sim-study sample"
    try:
        meta = json.loads((d / "robots.json").read_text())
        rows = [json.loads(line) for line in (d / "trials.jsonl").read_text().splitlines() if line.strip()]
    except (OSError, ValueError) as e:
        raise ValueError(f"--from {d}: not a sample study's output ({e}); {fix}") from None
    except RecursionError:
        raise ValueError(f"--from {d}: not a sample study's output (nested too deeply); {fix}") from None
    try:               # the shapes sample_study.write gives them, or one line
        robots = [{k: r[k] for k in ("robot", "params", "feasible", "reason")} for r in meta["robots"]]
        missing = [p for p in space.names if robots and p not in robots[0]["params"]]
        if missing:
            raise ValueError(f"--from {d}: its robots lack {', '.join(missing)}; give the --space it was drawn from")
        return {"robots": robots, "trials": rows, "summary": summarise(rows, meta["study"]["a_vs"]), **meta["study"]}
    except (KeyError, TypeError, AttributeError) as e:
        raise ValueError(f"--from {d}: its robots.json or trials.jsonl is not as sim-study wrote it "
                         f"({type(e).__name__}: {str(e)[:60]}); {fix}") from None


def handler(args) -> int:
    from polypod.lab import identify, sample_study
    from polypod.lab.design_space import load_space
    refuse_clashes(args, ("identify.json",) + (() if args.from_dir else sample_study.OUTPUT_FILES))
    space = restrict(load_space(args.space, board=args.board), args.params)
    a_vs = tuple(sample_study.A_V_DEG)
    targets = identify.load_targets(args.targets, a_vs)
    if args.from_dir:
        st = _from_dir(Path(args.from_dir), space)
        need = [t for t in identify.terrains_of(targets) if t not in st["terrains"]]
        if need:
            raise ValueError(f"--from {args.from_dir}: the study walked no {', '.join(need)}; the targets need it")
    else:
        if _check(args):
            return 2
        robots = _robots(space, args)

        def score(stats):
            return -identify.discrepancy(stats, targets, args.z)
        st = sample_study.study(space, robots, _runner(args), seeds=args.seeds, cycles=args.cycles, sim=args.sim,
                                rounds=args.rounds, terrains=identify.terrains_of(targets), a_vs=a_vs, score=score)
        if args.out:
            for p in sample_study.write(st, args.out):
                print(f"# wrote {p}")
    result = identify.judge(st, space, targets, args.z)
    for line in identify.report(result, targets, space):
        print(line)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "identify.json").write_text(json.dumps(sample_study._clean(result), indent=1) + "\n")
        print(f"# wrote {out / 'identify.json'}")
    return 0


def register(subparsers) -> None:
    from polypod.cli.common import add_log_options, number
    from polypod.lab.identify import PAPER_TARGETS
    p = subparsers.add_parser("identify", help="robots of the design space consistent with observations",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("targets", nargs="?", default=str(PAPER_TARGETS),
                   help="targets file (default: the paper's open-loop results)")
    p.add_argument("--board", default="centipede12", help="board name or .toml path (default centipede12)")
    p.add_argument("--sample", type=number(1, MAX_ROBOTS, integer=True), default=64, metavar="N",
                   help=f"robots drawn, 1..{MAX_ROBOTS} (default 64)")
    p.add_argument("--seeds", type=number(1, 1000, integer=True), default=2,
                   help="rough-terrain seeds per robot in the screen, 1..1000 (default 2)")
    p.add_argument("--cycles", type=number(0, 1000, lo_open=True), default=3.0,
                   help="gait cycles per trial, > 0 and <= 1000 (default 3)")
    p.add_argument("--z", type=number(0, 100), default=2.0,
                   help="standard errors a statistic may miss by, 0..100 (default 2)")
    p.add_argument("--from", dest="from_dir", default=None, metavar="DIR",
                   help="judge the trial rows of an earlier sim-study sample --out DIR instead of walking")
    add_log_options(p, "no progress on stderr")
    add_sample_arguments(p)
    from polypod.cli.common import add_study_options
    add_study_options(p)
    p.set_defaults(func=handler)
