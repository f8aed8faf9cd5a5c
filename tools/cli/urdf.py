"""`polypod urdf --out FILE`: the robot's URDF model from a board (sim_hal/urdf.py), for
ROS (robot_state_publisher, rviz), Foxglove's 3D panel and the libraries that read
URDF; MuJoCo loads it too (`python -m mujoco.viewer --mjcf FILE`)."""
from __future__ import annotations

from polypod.cli.common import add_board_options, add_force_option, board_inputs, load, refuse_overwrite


def register(sub) -> None:
    p = sub.add_parser("urdf", help="write the robot's URDF model (links, joints and limits, masses) of a board",
                       description="Write the robot of a board as URDF: links with masses and inertias, the "
                                   "board's joints with their limits and axes, and each leg's passive lift pivot "
                                   "and knee. The same bodies as `polypod mjcf`, without the cables, bands and "
                                   "terrain URDF cannot describe.")
    add_board_options(p)
    p.add_argument("--out", required=True, metavar="FILE", help="the .urdf file to write (- for standard output)")
    add_force_option(p)
    p.set_defaults(func=write_urdf)


def write_urdf(args) -> int:
    from polypod.boards.files import write_atomic
    from polypod.sim.urdf import build_urdf
    board = load(args)
    refuse_overwrite({"--out": args.out}, board_inputs(board), force=args.force)
    write_atomic(args.out, build_urdf(board))
    if args.out == "-":
        return 0
    n = board.modules
    print(f"wrote {args.out}: {board.name}, {10 * n + 1} links, {4 * n} servo joints, {4 * n} passive leg joints "
          f"(lift pivot and knee per leg) and {2 * n} toe frames")
    return 0
