"""`polypod surrogate identify | agreement`: the kinematic simulator identified from the
physics one on flat ground, and their agreement on rough ground (polypod.lab.surrogate)."""
from __future__ import annotations

import json
import sys

from polypod.cli.common import add_log_options, number, refuse_overwrite
from polypod.lab import surrogate
from polypod.lab.surrogate import agreement, identify, identify_table, markdown, write_identified


def handler(args) -> int:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        from polypod import install_hint
        raise ValueError(f"surrogate needs MuJoCo (the physics simulator): {install_hint('physics')}") from None
    if args.action == "identify":
        res = identify(args.workers, progress=not args.quiet)
        if args.json:
            print(json.dumps({k: res[k] for k in ("values", "cost", "prior_cost", "physics", "kinematic", "prior")},
                             default=str))
        else:
            print("\n".join(identify_table(res)))
        if args.write:
            print(f"wrote {write_identified(res['values'])}", file=sys.stderr)
        return 0
    refuse_overwrite({"--results": args.results}, {})
    res = agreement(args.seeds, args.seed, args.workers, args.results, progress=not args.quiet)
    if args.json:
        print(json.dumps(res, default=str))
    else:
        print("\n".join(markdown(res)))
    return 0


def register(sub) -> None:
    p = sub.add_parser("surrogate", help="identify the kinematic simulator from the physics one (flat), test on rough",
                       description=surrogate.__doc__.split("\n\n")[1])
    p.add_argument("action", choices=("identify", "agreement"),
                   help="identify: fit the kinematic constants on flat ground; agreement: compare on rough ground")
    p.add_argument("--write", action="store_true", help="identify: write sim_hal/kinematic_identified.toml")
    p.add_argument("--seeds", type=number(2, 1000, integer=True), default=16,
                   help="agreement: rough-ground seeds, 2..1000 (a standard error needs two; default 16)")
    p.add_argument("--seed", type=number(0, 2**31, integer=True), default=1,
                   help="agreement: first seed, 0..2147483648 (default 1, as av-sweep)")
    p.add_argument("--results", default=None, metavar="JSONL",
                   help="agreement: keep finished trials here and reuse them (only changed trials run again)")
    p.add_argument("--workers", type=number(1, 1024, integer=True), default=None,
                   help="processes, 1..1024 (default: all cores)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    add_log_options(p, "no progress on stderr")
    p.set_defaults(func=handler)
