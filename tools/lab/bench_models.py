"""Timings of the paper's models (for `polypod bench`): best of repeated runs, in ms."""
from __future__ import annotations

import math
import time

import numpy as np

from polypod.firmware.contact_model import ContactModel
from polypod.lab.speed_model import flat_ground_slip, speed_band


def _best_ms(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def bench(board_name: str = "centipede12") -> list[str]:
    """Timings of the models (for `polypod bench`): best of repeated runs, in ms."""
    from polypod import boards
    board = boards.load_board(board_name)
    t0 = time.perf_counter()
    model = ContactModel(board)
    build_ms = (time.perf_counter() - t0) * 1e3
    r_g = np.linspace(0.0, 0.5, 11)
    a_v = np.radians(np.linspace(0.0, 50.0, 51))
    grid_ms = _best_ms(lambda: model.grid(r_g, a_v), 20)
    inv_ms = _best_ms(lambda: model.invert(0.6, math.radians(20.0)), 10)
    best_ms = _best_ms(lambda: model.best_a_v(0.32, a_v), 20)
    t0 = time.perf_counter()
    beta, pr, v_open = flat_ground_slip(board)
    slip_ms = (time.perf_counter() - t0) * 1e3
    gam = np.linspace(0.0, 1.0, 101)
    band_ms = _best_ms(lambda: speed_band(beta, pr, gam, 1.0), 20)
    return [
        f"models ({board.name}): Model 2 set-up ({model.samples} stance samples) {build_ms:.2f} ms",
        f"models: Model 2 grid {len(r_g)} R_g x {len(a_v)} A_v {grid_ms:.2f} ms (best of 20)",
        f"models: invert one gamma (bisection) {inv_ms:.2f} ms; best A_v at one R_g over 51 {best_ms:.2f} ms",
        f"models: default slip distribution from the gait {slip_ms:.1f} ms; Model 1 band at 101 gammas {band_ms:.3f} ms",
    ]
