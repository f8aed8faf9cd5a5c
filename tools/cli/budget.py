"""`polypod budget`: bytes and wire time of each bus transaction per tick, and the
highest loop rate the board's buses carry."""
from __future__ import annotations

from polypod.cli.common import add_board_options, add_json_option, load, print_json


def register(sub) -> None:
    p = sub.add_parser("budget", help="bus budget per tick and the highest loop rate",
                       description="Bytes and wire time of every bus transaction of one loop tick (servo bus and "
                                   "I2C), the worst tick against the loop period, and the highest loop rate the "
                                   "board's buses carry. Reads no hardware.")
    add_board_options(p)
    add_json_option(p, "every transaction, the worst tick per bus, the highest rate")
    p.set_defaults(func=budget)


def budget(args) -> int:
    from polypod.hal.budget import budget_record, budget_table
    board = load(args)
    if args.json:
        print_json(budget_record(board))
    else:
        print(budget_table(board))
    return 0
