"""`polypod board`: the shipped boards, and copies of them that the user owns.

A shipped board given by name lives inside the installed package and is read-only
(commands that write a calibration refuse it); `copy` makes a file of your own to
edit and calibrate.
"""
from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("board", help="list the shipped boards, or copy one to a file of your own",
                       description="The boards shipped with polypod are read-only inside the installed package: "
                                   "copy one to a path of your own to edit it and calibrate the robot "
                                   "(calibrate writes its calibration file beside it).")
    actions = p.add_subparsers(dest="board_command", metavar="ACTION")
    actions.required = True
    a = actions.add_parser("list", help="the shipped boards")
    from polypod.cli.common import add_json_option
    add_json_option(a, "a list: name, modules, legs, description")
    a.set_defaults(func=list_cmd)
    a = actions.add_parser("copy", help="copy a shipped board to a file of your own")
    a.add_argument("name", help="a shipped board's name")
    a.add_argument("path", help="where the copy goes: a .toml file, or a folder (NAME.toml in it); "
                                "- for standard output")
    a.add_argument("--force", action="store_true", help="replace a file that is there")
    a.set_defaults(func=copy_cmd)


def list_cmd(args) -> int:
    from polypod import boards
    from polypod.cli.common import print_json
    shipped = [boards.load_board(name) for name in boards.board_names()]
    if args.json:
        print_json([{"name": b.name, "modules": b.modules, "legs": len(b.legs), "description": b.description}
                    for b in shipped])
        return 0
    for b in shipped:
        print(f"{b.name:<14} {b.modules} modules, {len(b.legs)} legs: {b.description}")
    return 0


def copy_cmd(args) -> int:
    from polypod import boards
    if args.name not in boards.board_names():
        raise ValueError(f"no shipped board {args.name!r}; shipped: {', '.join(boards.board_names())}")
    from polypod.cli.common import refuse_overwrite
    src = boards.BOARDS_DIR / f"{args.name}.toml"
    from polypod.boards.files import write_atomic
    if args.path == "-":
        write_atomic("-", src.read_text(encoding="utf-8"))
        return 0
    dst = Path(args.path)
    if dst.is_dir():
        dst = dst / src.name
    if dst.suffix != ".toml":
        raise ValueError(f"{args.path}: a board file ends in .toml (or give a folder)")
    refuse_overwrite({"board copy": str(dst)}, {}, force=args.force)   # inside the package: even with --force
    write_atomic(dst, src.read_text(encoding="utf-8"))
    print(f"{args.name} copied to {dst}: edit it there, then polypod calibrate zero --board {dst} "
          "(the calibration file goes beside it)")
    return 0
