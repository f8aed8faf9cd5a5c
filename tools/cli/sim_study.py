"""`polypod sim-study params | cases TERRAIN | sample N`: the physics simulator's studies.

`params`: the parameter study (polypod.lab.sim_study): speed and gamma against A_v for
each of five physical parameters at three values. `cases TERRAIN`: where contact is
lost, stance samples split into Model 2's four cases (polypod.lab.contact_cases).
`sample N`: N robots drawn over the design space (polypod.lab.sample_study, judged by
`polypod identify`). Each subcommand takes only its own options.
"""
from __future__ import annotations

import math

from polypod.cli.common import add_log_options, add_study_options, board_files, number, refuse_overwrite


def register(subparsers) -> None:
    from polypod.cli.identify import MAX_ROBOTS, add_sample_arguments
    from polypod.lab import sim_study
    p = subparsers.add_parser("sim-study", help="the physics simulator's studies: params, cases, sample",
                              description=__doc__.split("\n\n")[1])
    sub = p.add_subparsers(dest="study", metavar="STUDY")
    sub.required = True

    params = sub.add_parser("params", help="speed and gamma against A_v, parameter by parameter",
                            description=sim_study.__doc__.split("\n\n")[1])
    _walk_options(params, seeds=20)
    add_log_options(params, "no progress on stderr")
    add_study_options(params)
    params.set_defaults(func=params_cmd)

    cases = sub.add_parser("cases", help="where contact is lost: stance samples in Model 2's four cases",
                           description="Where contact is lost on TERRAIN, stance samples split into Model 2's "
                                       "four cases (ground lower/higher than the legs nearby stand on x the wave "
                                       "lowering/lifting the leg) at each A_v, open loop, with the rigid chain's "
                                       "pivot heights (polypod.sim.chain).")
    cases.add_argument("terrain", metavar="TERRAIN", help="e.g. rugose:0.32 or flat")
    _walk_options(cases, seeds=20)
    cases.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a board value, e.g. --set gait.xi=1.5 (validated like the file)")
    cases.add_argument("--physics", action="append", default=[], metavar="FIELD=VALUE",
                       help="change a physics simulator parameter (sim_hal/physics_params.py), e.g. --physics "
                            "servo_saturation_error_rad=0.22")
    cases.add_argument("--workers", type=number(1, 1024, integer=True), default=None, metavar="N",
                       help="processes on this machine, 1..1024 (default: all cores)")
    cases.set_defaults(func=cases_cmd)

    sample = sub.add_parser("sample", help="N robots drawn over the design space (see polypod identify)",
                            description="N robots drawn over the design space, each walked on the paper's "
                                        "terrains; `polypod identify --from DIR` judges them.")
    sample.add_argument("sample", type=number(1, MAX_ROBOTS, integer=True), metavar="N",
                        help=f"robots drawn, 1..{MAX_ROBOTS}")
    sample.add_argument("--board", default="centipede12", help="board name or .toml path (default centipede12)")
    sample.add_argument("--seeds", type=number(1, 1000, integer=True), default=2,
                        help="rough-terrain seeds per robot, 1..1000 (default 2)")
    sample.add_argument("--cycles", type=number(0, 1000, lo_open=True), default=3.0,
                        help="gait cycles per trial, > 0 and <= 1000 (default 3)")
    sample.add_argument("--a-v", default="", help="comma-separated increasing A_v in degrees from 0 (default 0,20,40)")
    add_log_options(sample, "no progress on stderr")
    add_sample_arguments(sample)
    add_study_options(sample)
    sample.set_defaults(func=sample_cmd)


def _walk_options(p, seeds: int) -> None:
    p.add_argument("--board", default="centipede12", help="board name or .toml path (default centipede12)")
    p.add_argument("--seeds", type=number(1, 1000, integer=True), default=seeds,
                   help=f"rough-terrain seeds per condition, 1..1000 (default {seeds})")
    p.add_argument("--cycles", type=number(0, 1000, lo_open=True), default=3.0,
                   help="gait cycles per trial, > 0 and <= 1000 (default 3)")
    p.add_argument("--a-v", default="", help="comma-separated A_v in degrees (default 0,20,40)")


def _need_mujoco() -> None:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        from polypod import install_hint
        raise ValueError(f"sim-study needs MuJoCo: {install_hint('physics')}") from None


def _a_vs(args) -> tuple[float, ...]:
    from polypod.lab.sim_study import A_V_DEG
    return tuple(float(x) for x in args.a_v.split(",")) if args.a_v else A_V_DEG


def params_cmd(args) -> int:
    from polypod.lab.sim_study import study, tables
    refuse_overwrite({"--results": args.results}, board_files(args.board))
    _need_mujoco()
    st = study(args.board, args.seeds, args.cycles, _a_vs(args), args.workers, not args.quiet, args.scheduler,
               args.results)
    for line in tables(st):
        print(line)
    return 0


def cases_cmd(args) -> int:
    """Stance contact in Model 2's four cases at each A_v (polypod.lab.contact_cases)."""
    from polypod import boards
    from polypod.lab.contact_cases import lowering_m, study as cases_study, table
    from polypod.lab.trials import default_executor
    _need_mujoco()
    a_vs = _a_vs(args)
    board = boards.load_board(args.board, args.set)       # a bad --set fails here, before any walking
    physics = physics_changes(args.physics)
    executor = default_executor(args.workers)
    try:
        st = cases_study(args.board, args.terrain, args.seeds, a_vs, args.cycles, overrides=tuple(args.set),
                         sim_params=physics, executor=executor)
    finally:
        if executor is not None:
            executor.shutdown()
    a = math.radians(max(a_vs))
    print(f"# {args.board}{''.join(' --set ' + s for s in args.set)}{''.join(' --physics ' + s for s in args.physics)}"
          f" on {args.terrain}, open loop, {args.seeds} seeds x "
          f"{args.cycles:g} cycles: stance samples by ground (lower/higher than the legs nearby stand on) and by the "
          f"wave (lowering/lifting the leg)")
    print(f"# chain geometry (polypod.sim.chain): a joint bent down by {max(a_vs):g} deg lowers its module's pivot "
          f"{1000 * lowering_m(board, a):+.1f} mm (negative: raises it); Model 2 reads d_l sin(theta_v) = "
          f"{1000 * board.geometry.d_l_m * math.sin(a):+.1f} mm")
    for line in table(st):
        print(line)
    return 0


def physics_changes(items: list[str]) -> tuple[tuple[str, float], ...]:
    """`--physics FIELD=VALUE` items as PhysicsParams changes, each field checked."""
    from polypod.sim.physics_params import DEFAULT
    out = []
    for item in items:
        name, _, text = item.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not isinstance(getattr(DEFAULT, name, None), float) or not math.isfinite(value):
            raise ValueError(f"--physics {item}: give FIELD=NUMBER with FIELD a number of PhysicsParams "
                             f"(sim_hal/physics_params.py), e.g. servo_saturation_error_rad=0.22")
        out.append((name, value))
    return tuple(out)


def sample_cmd(args) -> int:
    from polypod.cli.identify import sample_handler
    return sample_handler(args)
