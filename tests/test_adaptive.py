"""The `model` and `seek` amplitude controllers (firmware.adaptive)."""
from __future__ import annotations

import math

import pytest

from polypod import boards
from polypod.firmware.adaptive import MODEL_MAX_STEP_RAD, ModelController, SeekController
from polypod.firmware.controllers import CONTROLLERS, make_controller

DEG = math.pi / 180


@pytest.fixture(scope="module")
def board():
    return boards.load_board("centipede12")


def test_the_controller_table_has_exactly_the_boards_modes(board):
    assert tuple(CONTROLLERS) == boards.CONTROLLER_MODES
    assert CONTROLLERS["model"] is ModelController and CONTROLLERS["seek"] is SeekController
    assert isinstance(make_controller(board, "model"), ModelController)
    assert isinstance(make_controller(board, "seek"), SeekController)


# ---------------------------------------------------------------- model
def test_model_raises_on_rough_ground_and_lowers_back_on_flat(board):
    c = ModelController(board)
    m = c.model
    a = c.initial_rad()
    assert a == 0.0
    a = c.update(float(m.gamma(0.0, a)), a)           # flat ground, gamma = the flat value: stays
    assert a == 0.0
    history = []
    for _ in range(2):                                # terrain turns R_g 0.32: gamma as Model 2 predicts
        new = c.update(float(m.gamma(0.32, a)), a)
        assert abs(new - a) <= MODEL_MAX_STEP_RAD + 1e-12
        a = new
        history.append(a)
    assert history[0] > 0.0 and history[1] > history[0]
    assert c.r_g_estimate == pytest.approx(0.32, abs=1e-6)
    # Model 2 predicts the best gamma at R_g 0.32 is at the cap for this board
    best, _ = m.best_a_v(0.32, c.candidates_rad)
    assert c.target_rad == pytest.approx(float(best))
    high = a
    for _ in range(2):                                # flat again: gamma back to the flat value at this A_v
        a = c.update(float(m.gamma(0.0, a)), a)
    assert a < high
    for _ in range(10):
        a = c.update(float(m.gamma(0.0, a)), a)
    assert a == pytest.approx(0.0, abs=1e-12)


def test_model_holds_without_gamma_and_stays_within_limits():
    b = boards.load_board("centipede12", ["controller.a_v_max_deg=25"])
    c = ModelController(b)
    a = 0.0
    for _ in range(6):
        a = c.update(float(c.model.gamma(0.32, a)), a)
        assert 0.0 <= a <= 25 * DEG + 1e-12
    assert a == pytest.approx(25 * DEG)
    assert c.update(None, a) == a


# ---------------------------------------------------------------- seek
def _run_seek(board, curve, updates=40):
    c = SeekController(board)
    a = c.initial_rad()
    centres, probes = [], []
    for _ in range(updates):
        a = c.update(curve(a), a)
        assert c.a_min_rad - 1e-12 <= a <= c.a_max_rad + 1e-12
        centres.append(c.centre_rad)
        probes.append(a)
    return centres, probes


@pytest.mark.parametrize("start_deg", [0, 25, 45])
def test_seek_finds_the_peak_of_a_parabola(start_deg):
    b = boards.load_board("centipede12", [f"controller.a_v_start_deg={start_deg}"])
    peak = 22 * DEG
    centres, probes = _run_seek(b, lambda a: 0.6 - 2.0 * (a - peak) ** 2)
    assert all(abs(x - peak) < 1.5 * DEG for x in centres[-10:])
    assert all(abs(x - peak) < 1.5 * DEG + 2 * DEG + 1e-12 for x in probes[-10:])   # dither 2 deg


def test_seek_peak_off_its_grid():
    b = boards.load_board("centipede12", ["controller.a_v_start_deg=10"])
    peak = 31.7 * DEG
    centres, _ = _run_seek(b, lambda a: 0.9 - 5.0 * (a - peak) ** 2)
    assert all(abs(x - peak) < 1.5 * DEG for x in centres[-10:])


def test_seek_goes_to_the_minimum_when_gamma_falls_with_a_v():
    b = boards.load_board("centipede12", ["controller.a_v_start_deg=30"])
    centres, probes = _run_seek(b, lambda a: 1.0 - 0.8 * a)
    assert centres[-1] == b.controller.a_v_min_rad
    assert max(probes[-10:]) <= b.controller.a_v_min_rad + 2 * DEG + 1e-12


def test_seek_goes_to_the_cap_when_gamma_rises_with_a_v(board):
    centres, probes = _run_seek(board, lambda a: 0.3 + 0.2 * a)
    assert centres[-1] == board.controller.a_v_max_rad
    assert min(probes[-10:]) >= board.controller.a_v_max_rad - 2 * DEG - 1e-12


def test_seek_holds_without_gamma_and_resumes(board):
    c = SeekController(board)
    a = c.initial_rad()
    a = c.update(0.5, a)                             # the + probe measured, now the - probe
    centre = c.centre_rad
    assert c.update(None, a) == a and c.centre_rad == centre
    a2 = c.update(0.4, a)                            # - probe lower: gamma rises with A_v, move up
    assert c.centre_rad > centre and a2 > a


def test_seek_rejects_bad_parameters(board):
    with pytest.raises(ValueError):
        SeekController(board, dither_rad=0.0)
    with pytest.raises(ValueError):
        SeekController(board, step_min_rad=0.1, step_rad=0.05)
