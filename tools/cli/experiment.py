"""`polypod experiment NAME`: one of the paper's experiments (polypod.lab.experiments)
on a simulator or, with --hardware, on the robot; its options, the table, `--json`,
`--plot` and `--targets`."""
from __future__ import annotations

import json
import math
import os
import sys

from polypod.cli.common import (add_log_options, add_study_options, board_files, log_level, number, refuse_overwrite,
                                setup_logging, stdout_taken)
from polypod.lab import experiments as lab

JSON_HELP = ("print one JSON object: experiment, sim (hardware on the robot, with board), trials (per condition "
             "asked for) and rows, one per condition: its fields (legs, terrain, controller, the swept value or "
             "condition), trials (measured), cycles, speed_blc_mean, speed_blc_std, gamma_mean, gamma_std, "
             "a_v_deg_mean and, against its baseline, baseline, diff_blc, diff_se_blc, gain, std_ratio")
ON_THE_ROBOT = sorted(set(lab.EXPERIMENTS) - set(lab.SIMULATOR_ONLY))


def register(sub) -> None:
    p = sub.add_parser("experiment", help="repeat one of the paper's experiments on a simulator or the robot",
                       description="Experiments: " + ", ".join(lab.EXPERIMENTS) + ". With --hardware, on the "
                                   "robot: before each trial place it at the start and press Enter (s skips, r "
                                   "walks the last again, q stops), then give how far it went.")
    p.add_argument("name", choices=sorted(lab.EXPERIMENTS), help="which experiment (docs/results.md)")
    p.add_argument("--sim", choices=("kinematic", "physics"), default=None,
                   help="simulator (default: physics when mujoco is installed)")
    p.add_argument("--trials", type=number(1, 1000, integer=True), default=None,
                   help="trials per condition, 1..1000 (default: the paper's)")
    p.add_argument("--cycles", type=number(0, 1000, lo_open=True), default=None,
                   help="gait cycles per trial, > 0 and <= 1000 (default: the paper's)")
    p.add_argument("--legs", default=None, help="robots to run: 8, 12 or 8,12 (default: the paper's)")
    p.add_argument("--seed", type=number(0, 2**31, integer=True), default=1,
                   help="first terrain seed, 0..2147483648; trial j uses seed + j (on the robot: repetition j)")
    add_study_options(p)
    p.add_argument("--terrain-file", default=None, metavar="CSV", help="run on a measured height grid instead")
    p.add_argument("--robot", default=None, metavar="IDENTIFY_JSON[:N]",
                   help="walk a robot of `polypod identify --out DIR` (DIR/identify.json: its best-ranked robot; "
                        ":N robot N): its board overrides on each board and its physics parameters (--sim physics)")
    p.add_argument("--hardware", action="store_true",
                   help="walk the trials on the robot of --board (" + ", ".join(ON_THE_ROBOT) + "), the operator "
                        "placing it before each and giving its displacement; give --results to keep and resume")
    p.add_argument("--board", default=None, metavar="PATH",
                   help="the robot's board file (as for `polypod run --hardware`): with --hardware the robot it "
                        "describes; on a simulator that board walks instead of centipede8 / centipede12")
    p.add_argument("--only", action="append", default=[], metavar="FIELD=VALUE[,VALUE]",
                   help="walk only the conditions whose FIELD (a column of the table: terrain, a_v_deg, ...) has "
                        "one of these values, e.g. --only terrain=rugose:0.17 --only a_v_deg=20,30")
    p.add_argument("--prompts", choices=("ask", "auto"), default="ask",
                   help="with --hardware: ask the operator (default), or auto: answer every prompt with Enter and "
                        "read each displacement from --tracking (a virtual robot, `polypod emulate --physics`, "
                        "places itself and writes the track)")
    p.add_argument("--tracking", default=None, metavar="CSV",
                   help="with --hardware: read each trial's displacement from this CSV (header time_s,x_m; one "
                        "row per sample of the trial just walked, written after each trial) instead of typing it")
    p.add_argument("--targets", default=None, metavar="TOML",
                   help="av-sweep: also write its open-loop results as a targets file for `polypod identify TOML` "
                        "(- for standard output)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.add_argument("--plot", default=None, metavar="PNG",
                   help="also draw the results into this PNG file (- for standard output)")
    add_log_options(p, "no progress on stderr (on the robot: no cycle lines)")
    p.set_defaults(func=experiment)


def _default_sim() -> str:
    import importlib.util
    return "physics" if importlib.util.find_spec("mujoco") else "kinematic"


def _check_hardware(args) -> None:
    """The options of a run on the robot, before anything is read or moved."""
    if not args.hardware:
        for option, value in (("--tracking", args.tracking), ("--prompts auto", args.prompts == "auto")):
            if value:
                raise ValueError(f"{option} is an option of --hardware (a simulator measures its own "
                                 "displacement); add --hardware or drop it")
        return
    if args.prompts == "auto" and not args.tracking:
        raise ValueError("--prompts auto needs --tracking CSV: with nobody to type it, each displacement is read "
                         "from the tracking file (`polypod emulate --physics` writes one)")
    if args.name in lab.SIMULATOR_ONLY:
        raise ValueError(f"experiment {args.name} runs on a simulator only: {lab.SIMULATOR_ONLY[args.name]}; "
                         "on the robot: " + ", ".join(ON_THE_ROBOT))
    if not args.board:
        raise ValueError("--hardware needs --board PATH: the robot's board file (as for `polypod run --hardware`)")
    given = [o for o, v in (("--sim", args.sim), ("--terrain-file", args.terrain_file), ("--robot", args.robot),
                            ("--workers", args.workers), ("--scheduler", args.scheduler)) if v is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: simulator options; drop them with --hardware (the robot walks "
                         "the terrain you put it on, one trial at a time)")


def experiment(args) -> int:
    _check_hardware(args)
    sim = "hardware" if args.hardware else args.sim or _default_sim()
    paper_trials, paper_legs = lab.defaults(args.name)
    trials = args.trials if args.trials is not None else paper_trials
    if trials < 1 or (args.cycles is not None and args.cycles <= 0):
        raise ValueError("--trials must be >= 1 and --cycles > 0")
    if args.targets and args.name != "av-sweep":
        raise ValueError(f"--targets: identify's targets are open-loop results, which av-sweep measures, not "
                         f"{args.name}; drop --targets or run av-sweep")
    robot_file = lab.robot_spec(args.robot)[0] if args.robot else None
    refuse_overwrite({"--plot": args.plot, "--results": args.results, "--targets": args.targets,
                      "--json": "-" if args.json else None},
                     {"terrain file": args.terrain_file, "--robot file": robot_file, "tracking file": args.tracking,
                      **(board_files(args.board) if args.board else {})}, force=args.force)
    setup = lab.Setup(args.name, sim=sim, trials=trials, cycles=args.cycles, seed=args.seed,
                      terrain_file=args.terrain_file, workers=args.workers, scheduler=args.scheduler,
                      results=args.results, progress=not args.quiet, only=lab.parse_only(args.only))
    if args.hardware:
        board = _on_the_robot(args, setup)
    else:
        board = None
        legs = args.legs or ",".join(str(n) for n in paper_legs)
        setup.robot_overrides, setup.robot_params = lab.load_robot(args.robot, sim) if args.robot else ((), ())
        if args.board:
            setup.legs, setup.boards = _board_legs(args), {}
            setup.boards[setup.legs[0]] = args.board
        elif any(x not in ("8", "12") for x in legs.split(",")):
            raise ValueError("--legs takes 8, 12 or 8,12")
        else:
            setup.legs = tuple(int(x) for x in legs.split(","))
    if args.targets and len(setup.legs) != 1:
        raise ValueError("--targets: identify fits one robot; give --legs 8 or --legs 12")
    rows = lab.run(setup)
    if args.hardware and setup.executor.stopped:
        kept = f"kept in {args.results}; run again with --results {args.results}" if args.results else \
            "not kept (give --results PATH to keep them); run again"
        print(f"experiment {args.name}: stopped by the operator; {setup.executor.walked} trials walked in this "
              f"session, {kept} to walk the rest", file=sys.stderr)
    if args.targets:
        source = (f"on the robot, board {board.name} ({args.board})" if board else f"{sim} simulator, "
                  f"{setup.legs[0]} legs") + f", {trials} trials per condition"
        from polypod.boards.files import write_atomic
        write_atomic(args.targets, lab.targets(setup, source))
    if args.plot:
        lab.plot(rows, args.name, args.plot)
    out = sys.stderr if args.json or stdout_taken(args.plot, args.targets) else sys.stdout
    if args.json:
        where = {"board": args.board} if board else {}
        print(json.dumps({"experiment": args.name, "sim": sim, **where, "trials": trials,
                          "rows": [_jsonable(r) for r in rows]}))
    else:
        where = f"on the robot, board {board.name}" if board else f"{sim} simulator"
        print(f"experiment {args.name} ({where}, {trials} trials per condition)", file=out)
        print(lab.format_table(rows), file=out)
    if args.targets and args.targets != "-":
        print(f"targets written to {os.path.abspath(args.targets)} (polypod identify {args.targets})", file=out)
    if args.plot and args.plot != "-":
        print(f"plot written to {os.path.abspath(args.plot)}", file=out)
    return 0


def _on_the_robot(args, setup):
    """The board, the legs and the operator of a run on the robot; the bus rate checked
    before any prompt."""
    from polypod import boards
    from polypod.hal.budget import check_rate
    from polypod.lab.trials import OnTheRobot
    board = boards.load_board(args.board)
    check_rate(board)
    setup.legs = _board_legs(args, board)
    setup.boards = {setup.legs[0]: args.board}
    log = setup_logging(log_level(args), cycles_to_stderr=True)
    setup.executor = OnTheRobot(log, setup.trials, setup.seed, args.tracking, auto=args.prompts == "auto")
    return board


def _board_legs(args, board=None) -> tuple[int]:
    """(legs,) of the --board robot; a --legs that says otherwise is refused."""
    from polypod import boards
    legs = len((board or boards.load_board(args.board)).legs)
    if args.legs and args.legs != str(legs):
        raise ValueError(f"--legs {args.legs}: the robot of {args.board} has {legs} legs; drop --legs with --board")
    return (legs,)


def _jsonable(r: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
