"""`polypod plot TELEMETRY --out DIR`: figures of a run from its telemetry file.

- contact_map.png: each leg's sensed contact over the cycles (the paper's Fig. 4B /
  11B), with the ideal stance it should follow shaded beneath;
- gamma_av.png: gamma_s and A_v cycle by cycle (the paper's Fig. 11A).
"""
from __future__ import annotations

import os

FIGURES = ("contact_map.png", "gamma_av.png")


def register(sub) -> None:
    from polypod.cli.common import add_force_option
    p = sub.add_parser("plot", help="draw the contact map and the gamma / A_v history of a run",
                       description="From a telemetry file: the contact map (sensed contact beside the ideal "
                                   "stance, every leg over every cycle) and the gamma and A_v history, as PNG files "
                                   "in DIR. Needs matplotlib (the plot extra).")
    p.add_argument("telemetry", help="a telemetry file written by polypod run --telemetry")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files")
    add_force_option(p)
    p.set_defaults(func=plot_run)


def _matplotlib():
    try:
        import matplotlib
    except ModuleNotFoundError:
        from polypod import install_hint
        raise ValueError(f"plotting needs matplotlib: {install_hint('plot')}") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def ideal_stance(board, cycles: int, bins: int) -> list[list[int]]:
    """Per leg, 1 where the gait's ideal contact pattern has it in stance, at the centre
    of each of `bins` phase bins of each cycle (the bins of the telemetry's contact map)."""
    from polypod.firmware.gait import Gait
    gait = Gait(board)
    period = board.gait.period_s
    per_bin = [gait.targets((b + 0.5) / bins * period, 0.0)[1] for b in range(bins)]
    return [[int(per_bin[b][k]) for _ in range(cycles) for b in range(bins)] for k in range(len(board.legs))]


def _board_of(header):
    from polypod import boards
    try:
        return boards.load_board(header.get("board_path") or header["board"])
    except (boards.BoardError, OSError):
        return None


CONTACT_CODES = "10? "      # a contact map's characters: contact, none, unknown, no sample


def _read(path: str) -> tuple[dict, list[dict]]:
    """(header, cycles) of a telemetry file, everything the figures use checked: a file that
    is not as `polypod run --telemetry` writes it is one line naming it and what is wrong."""
    from polypod.firmware.telemetry import read_telemetry
    fix = "give a telemetry file written by polypod run --telemetry"
    try:
        header, cycles, _ = read_telemetry(path)
    except RecursionError:
        raise ValueError(f"{path}: a line is nested too deeply to be telemetry; {fix}") from None
    except AttributeError:                         # rec.get on a line that is JSON but not an object
        raise ValueError(f"{path}: a line is not a JSON object; {fix}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not UTF-8 text; {fix}") from None
    if not header or not cycles:
        raise ValueError(f"{path}: no header or no completed cycle; is it a polypod telemetry file?")
    legs = header.get("legs")
    if not (isinstance(legs, list) and legs and all(isinstance(leg, str) for leg in legs)):
        raise ValueError(f"{path}: its header has no list of leg names; {fix}")
    width = None
    for k, c in enumerate(cycles, 1):
        def bad(what: str) -> ValueError:
            return ValueError(f"{path}: cycle record {k}: {what}; {fix}")
        if not (isinstance(c.get("cycle"), int) and not isinstance(c.get("cycle"), bool)):
            raise bad("no cycle number")
        gamma, a_v = c.get("gamma"), c.get("a_v_deg")
        if gamma is not None and not (_finite(gamma) and 0 <= gamma <= 1):
            raise bad(f"gamma {str(gamma)[:20]} is not a contact ratio from 0 to 1")
        if not _finite(a_v):
            raise bad(f"a_v_deg {str(a_v)[:20]} is not a number")
        cmap = c.get("contact_map")
        if not isinstance(cmap, dict):
            raise bad("contact_map is not a table of legs")
        for leg in legs:
            row = cmap.get(leg)
            if not (isinstance(row, str) and row and all(ch in CONTACT_CODES for ch in row)):
                raise bad(f"contact_map.{leg} is not a string of {CONTACT_CODES.strip()!r} and spaces")
            if width is not None and len(row) != width:
                raise bad(f"contact_map.{leg} has {len(row)} phase bins, the others {width}")
            width = len(row)
    return header, cycles


def _finite(v) -> bool:
    import math
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def plot_run(args) -> int:
    import numpy as np

    from polypod.cli.common import refuse_overwrite
    for out in (args.out, *(os.path.join(args.out, name) for name in FIGURES)):
        refuse_overwrite({"--out": out}, {"telemetry file": args.telemetry}, folders={args.out}, force=args.force)
    header, cycles = _read(args.telemetry)
    plt = _matplotlib()
    os.makedirs(args.out, exist_ok=True)
    legs = header["legs"]
    code = {"1": 1.0, "0": 0.0, "?": np.nan, " ": np.nan}
    rows = [[code[ch] for c in cycles for ch in c["contact_map"][leg]] for leg in legs]
    img = np.array(rows)
    board = _board_of(header)
    ideal = None
    if board is not None and list(board.leg_names) == legs:
        ideal = np.array(ideal_stance(board, len(cycles), len(cycles[0]["contact_map"][legs[0]])), dtype=float)
    panels = [("ideal stance (black), the gait's contact pattern", ideal)] if ideal is not None else []
    panels.append((f"sensed contact (black, grey unknown) — {header['board']}, {header.get('terrain') or 'hardware'}",
                   img))
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, len(panels) * (0.35 * len(legs) + 1.2)), squeeze=False)
    cmap = plt.get_cmap("Greys").with_extremes(bad="0.75")
    for ax, (title, data) in zip(axes[:, 0], panels):
        ax.imshow(np.ma.masked_invalid(data), aspect="auto", interpolation="nearest", cmap=cmap, vmin=0, vmax=1,
                  extent=(0, len(cycles), len(legs) - 0.5, -0.5))
        ax.set_yticks(range(len(legs)), legs)
        ax.set_xlabel("gait cycle")
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    contact_png = os.path.join(args.out, FIGURES[0])
    fig.savefig(contact_png, dpi=120)
    plt.close(fig)

    k = [c["cycle"] for c in cycles]
    fig, ax1 = plt.subplots(figsize=(7, 4))
    ax1.plot(k, [np.nan if c["gamma"] is None else c["gamma"] for c in cycles], "o-", color="tab:blue")
    ax1.set_ylabel("gamma_s", color="tab:blue")
    ax1.set_ylim(0, 1.05)
    ax1.set_xlabel("gait cycle")
    ax2 = ax1.twinx()
    ax2.step(k, [c["a_v_deg"] for c in cycles], where="mid", color="tab:red")
    ax2.set_ylabel("A_v applied (deg)", color="tab:red")
    ax1.set_title(f"contact ratio and vertical amplitude — controller {header.get('controller')}")
    fig.tight_layout()
    gamma_png = os.path.join(args.out, FIGURES[1])
    fig.savefig(gamma_png, dpi=120)
    plt.close(fig)
    print(contact_png)
    print(gamma_png)
    return 0
