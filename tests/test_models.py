"""Model 2 (gamma from R_g and A_v), Model 1 (speed band from gamma) and `polypod model`.

Expected values are computed here by hand from the equations in firmware/CONVENTIONS.md
with math.erfc, with the readings documented in firmware/contact_model.py ([R1]..[R6]) and
lab/speed_model.py ([R7]..[R11]).
"""
from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from polypod import boards
from polypod.firmware import contact_model
from polypod.lab import bench_models, speed_model
from polypod.firmware.gait import leg_angle
from polypod.cli import model as model_cmd


@pytest.fixture(scope="module")
def board():
    return boards.load_board("centipede12")


@pytest.fixture(scope="module")
def model(board):
    return contact_model.ContactModel(board)


def test_erfc_matches_math_erfc_to_its_stated_accuracy():
    x = np.linspace(-3.0, 8.0, 4001)
    ref = np.array([math.erfc(v) for v in x])
    assert np.max(np.abs(contact_model.erfc(x) - ref) / ref) < 1.2e-7


def test_the_gait_grid_is_the_gait_at_random_times_on_every_board():
    """One gait law: the grid the models and the bench use is `Gait.sample`, joint for joint."""
    from polypod.firmware.gait import Gait
    rng = np.random.default_rng(7)
    variants = [("centipede12", []), ("centipede8", []), ("centipede12", ["gait.lift_lead_s=0.4", "gait.xi=1.5"]),
                ("centipede12", ["gait.vertical_phase_deg=40", "gait.period_s=3.5"])]
    for name, overrides in variants:
        g = Gait(boards.load_board(name, overrides))
        t = rng.uniform(-20.0, 200.0, 200)
        a_v = float(rng.uniform(0.0, 0.8))
        law = g.grid(t[:, None], a_v)
        joints, stance = law.joints(), law.stance()
        for k, tk in enumerate(t):
            want, want_stance = g.targets(float(tk), a_v)
            assert np.allclose(joints[k], want, atol=1e-12), (name, overrides, tk)
            assert list(stance[k]) == want_stance, (name, overrides, tk)
            assert np.allclose(law.right_leg_rad[k], [g.right_leg_angle(float(tk), i + 1)
                                                      for i in range(g.modules)], atol=1e-12)
    ph = np.linspace(0.0, 2 * math.pi, 97, endpoint=False)              # the leg law itself, phase by phase
    g = Gait(boards.load_board("centipede12"))
    want = [leg_angle(p, g.duty_factor, g.leg_amplitude_rad) for p in ph]
    t = (ph + g.coordination_rad) / g.omega_rad_s                     # module 1's left leg at those phases
    assert np.allclose(g.grid(t[:, None]).leg_yaw_rad[:, 0], want, atol=1e-12)


# ---------------------------------------------------------------- Model 2
def _gamma_without_wave_by_hand(geo, theta_leg_amp, r_g, m):
    """Closed form at A_v = 0 (CONVENTIONS.md, "Model 2"): h_r = h_l, h = 0; stance midpoints at D = 0.5."""
    sigma = 0.15 * r_g
    # Pr(|dH| > h_l | dH <= 0) = Pr(dH < -h_l) / Pr(dH <= 0) = 0.5 erfc(h_l / (sigma sqrt 2)) / 0.5
    p1 = 0.5 * math.erfc(geo.h_l_m / (sigma * math.sqrt(2))) / 0.5
    p2 = 0.0
    for k in range(m):
        phi = math.pi * (k + 0.5) / m                          # contact phase in the stance, D = 0.5
        theta = theta_leg_amp * math.cos(phi)                   # Theta cos(phi / 2D)
        d_s = (geo.h_l1_m + geo.h_l2_m) * (math.sin(theta_leg_amp) - math.sin(theta))
        dh = geo.h_l2_m * (1 - math.cos(math.asin(min(d_s / geo.h_l2_m, 1.0))))
        p2 += 0.5 * math.erfc(dh / (sigma * math.sqrt(2))) / 0.5 / m
    return 1 - (0.5 * p1 + 0.5 * p2), p1, p2


@pytest.mark.parametrize("r_g", [0.05, 0.17, 0.32])
def test_model2_without_vertical_wave_is_its_closed_form(board, model, r_g):
    want, p1, p2 = _gamma_without_wave_by_hand(board.geometry, board.gait.leg_amplitude_rad, r_g, model.samples)
    c = model.predict(r_g, 0.0)
    assert float(c.p_loss_1) == pytest.approx(p1, rel=3e-7)
    assert float(c.p_loss_2) == pytest.approx(p2, rel=3e-7)
    assert float(c.gamma) == pytest.approx(want, rel=3e-7)
    # on flat ground without the wave nothing is lost, so P_e = 1 - gamma
    assert float(c.p_e) == pytest.approx(1 - want, rel=1e-6)


def test_model2_with_the_vertical_wave_one_sample_by_hand(board):
    """One stance sample: its midpoint phi = pi/2 has theta_leg = 0, D_s = h_l1 + h_l2 times
    sin Theta (= h_l2 here, so dh' = h_l2), and theta_v = A_v cos(2 (pi/2 + coord)) with
    coord = (1/6 + 1/2) pi: cos(7 pi / 3) = 1/2, so theta_v = A_v / 2 (lowering)."""
    geo = board.geometry
    m1 = contact_model.ContactModel(board, samples=1)
    a_v, r_g = math.radians(40.0), 0.17
    th = a_v / 2
    sigma = 0.15 * r_g
    h_r = geo.d_l_m * math.sin(th) + geo.h_l_m * math.cos(th)
    d_s = (geo.h_l1_m + geo.h_l2_m) * math.sin(board.gait.leg_amplitude_rad)
    dh = geo.h_l2_m * (1 - math.cos(math.asin(min(d_s / geo.h_l2_m, 1.0))))
    up = dh - geo.d_l_m * math.sin(th)                      # dH + h > dh'  <=>  dH > dh' - h
    want = 1 - 0.5 * math.erfc(h_r / (sigma * math.sqrt(2))) - 0.5 * math.erfc(up / (sigma * math.sqrt(2)))
    assert float(m1.gamma(r_g, a_v)) == pytest.approx(want, rel=3e-7)
    # the board's vertical_phase enters: 180 deg flips theta_v to -A_v / 2 (lifting)
    flipped = contact_model.ContactModel(boards.load_board("centipede12", ["gait.vertical_phase_deg=180"]), samples=1)
    h_r = -geo.d_l_m * math.sin(th) + geo.h_l_m * math.cos(th)
    assert h_r < 0          # lifted above the stance plane: every drop, however small, is lost
    up = dh + geo.d_l_m * math.sin(th)
    want = 1 - 0.5 * 1.0 - 0.5 * math.erfc(up / (sigma * math.sqrt(2)))
    assert float(flipped.gamma(r_g, a_v)) == pytest.approx(want, rel=3e-7)


def test_flat_ground_without_wave_keeps_every_contact(model):
    c = model.predict(0.0, 0.0)
    assert float(c.gamma) == 1.0 and float(c.p_loss) == 0.0 and float(c.p_e) == 0.0


def test_flat_ground_counts_the_samples_the_wave_lifts_or_presses(board):
    """R_g = 0 is the sigma -> 0 limit [R5]: with one sample at theta_v = A_v / 2, A_v = 50 deg
    presses by d_l sin 25 deg < dh' = h_l2 and reaches h_r > 0: nothing lost. With
    vertical_phase 180 and A_v = 50 deg the pivot is lifted: h_r = -d_l sin 25 + h_l cos 25
    < 0 with this board's d_l, h_l, so the step-down half (p_1 = 0.5) is lost."""
    geo = board.geometry
    assert -geo.d_l_m * math.sin(math.radians(25)) + geo.h_l_m * math.cos(math.radians(25)) < 0
    a_v = math.radians(50.0)
    assert float(contact_model.ContactModel(board, samples=1).gamma(0.0, a_v)) == 1.0
    lifted = contact_model.ContactModel(boards.load_board("centipede12", ["gait.vertical_phase_deg=180"]), samples=1)
    c = lifted.predict(0.0, a_v)
    assert float(c.gamma) == 0.5 and float(c.gamma_flat) == 0.5 and float(c.p_e) == 0.0
    assert float(c.p_e_printed) == pytest.approx(0.5 / 0.5)    # the printed form is not 0 on flat ground


def test_gamma_falls_with_rugosity_at_every_amplitude(model):
    r_g = np.linspace(0.0, 0.6, 13)
    g = model.grid(r_g, np.radians([0, 10, 20, 30, 40, 50])).gamma
    assert np.all(np.diff(g, axis=0) < 0)


def test_larger_amplitude_starts_lower_on_flat_ground_but_falls_more_slowly(model):
    a_v = np.radians([0, 10, 20, 30, 40, 50])
    c = model.grid(np.array([0.0, 0.32]), a_v)
    flat, rough = c.gamma[0], c.gamma[1]
    assert np.all(np.diff(flat) < 0)                      # the wave lifts or presses stance feet
    drop = flat - rough
    assert np.all(np.diff(drop) < 0)                      # and makes gamma less sensitive to R_g
    assert np.array_equal(c.gamma_flat[1], flat)


def test_grid_broadcasts_like_pointwise_calls(model):
    r_g, a_v = np.array([0.0, 0.1, 0.32]), np.radians([0.0, 25.0])
    g = model.grid(r_g, a_v).gamma
    for i, r in enumerate(r_g):
        for j, a in enumerate(a_v):
            assert g[i, j] == pytest.approx(float(model.gamma(r, a)), abs=1e-15)


def test_inverting_model2_returns_the_rugosity_it_was_given(model):
    r_g = np.array([0.0, 0.02, 0.17, 0.32, 0.6])[:, None]
    a_v = np.radians([0.0, 10.0, 25.0, 50.0])[None, :]
    got = model.invert(model.gamma(r_g, a_v), a_v)
    assert np.allclose(got, np.broadcast_to(r_g, got.shape), atol=1e-6)
    assert float(model.invert(1.0, 0.0)) == pytest.approx(0.0, abs=1e-6)
    assert float(model.invert(0.0, 0.0)) == pytest.approx(contact_model.R_G_MAX, abs=1e-6)


def test_negative_rugosity_is_refused(model):
    with pytest.raises(ValueError):
        model.predict(-0.1, 0.0)


# ---------------------------------------------------------------- Model 1
BETA3 = np.radians([0.0, 90.0, 180.0])
PR3 = np.array([0.25, 0.5, 0.25])            # sum Pr cos beta = 0.25 - 0.25 = 0: steady state


def test_three_bin_band_by_hand():
    """F' + 1 = sum Pr w (1 + cos beta): per unit of contact weight bin 0 gives 2,
    bin 90 deg gives 1, bin 180 deg gives 0."""
    gam = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    lo, hi = speed_model.friction_band(BETA3, PR3, gam)
    # top edge fills 0 deg first (0.25), then 90 deg; bottom fills 180 deg first, then 90 deg
    want_hi = [-1.0, 0.25 * 2 - 1, 0.25 * 2 + 0.25 * 1 - 1, 0.25 * 2 + 0.5 * 1 - 1, 0.0]
    want_lo = [-1.0, 0.25 * 0 - 1, 0.25 * 0 + 0.25 * 1 - 1, 0.25 * 0 + 0.5 * 1 - 1, 0.0]
    assert np.allclose(hi, want_hi, atol=1e-12) and np.allclose(lo, want_lo, atol=1e-12)
    band = speed_model.speed_band(BETA3, PR3, gam, k=0.8)
    assert np.allclose(band.speed_high, 1 + 0.8 * np.array(want_hi), atol=1e-12)
    assert np.allclose(band.speed_low, 1 + 0.8 * np.array(want_lo), atol=1e-12)
    assert np.allclose(band.fit_high, 1.065 * (np.array(want_hi) + 1), atol=1e-12)
    assert np.allclose(band.fit_low, 1.065 * (np.array(want_lo) + 1), atol=1e-12)


def test_three_bin_band_off_steady_state_and_unnormalised():
    beta, pr = np.radians([0.0, 60.0, 120.0]), np.array([2.0, 3.0, 5.0])     # Pr 0.2, 0.3, 0.5
    lo, hi = speed_model.friction_band(beta, pr, np.array([0.4, 1.0]))
    # values per unit weight: 1 + cos = 2, 1.5, 0.5
    assert hi[0] == pytest.approx(0.2 * 2 + 0.2 * 1.5 - 1, abs=1e-12)
    assert lo[0] == pytest.approx(0.4 * 0.5 - 1, abs=1e-12)
    assert lo[1] == pytest.approx(0.2 * 1 + 0.3 * 0.5 + 0.5 * -0.5, abs=1e-12) == hi[1]


def test_band_ends_are_the_point_1_and_max_0_1_minus_k():
    for k in (0.4, 1.0, 1.6):
        band = speed_model.speed_band(BETA3, PR3, np.array([0.0, 1.0]), k)
        assert band.speed_low[1] == pytest.approx(1.0, abs=1e-12) == band.speed_high[1]
        assert band.speed_low[0] == pytest.approx(max(0.0, 1 - k), abs=1e-12) == band.speed_high[0]


def test_band_holds_every_consistent_weighting():
    rng = np.random.default_rng(3)
    beta = rng.uniform(-math.pi, math.pi, 7)
    pr = rng.uniform(0.1, 1.0, 7)
    pr /= pr.sum()
    for _ in range(200):
        w = rng.uniform(0, 1, 7)
        gamma = float(pr @ w)
        f = float(np.sum(pr * (w * np.cos(beta) - (1 - w))))
        lo, hi = speed_model.friction_band(beta, pr, gamma)
        assert lo - 1e-12 <= f <= hi + 1e-12


def test_k_from_lateral_speed_by_hand():
    # v_x = v_open everywhere: sin(atan(1)) = 1/sqrt 2 over a stance of pi
    assert speed_model.k_from_lateral_speed(0.03, np.full(50, 0.03)) == pytest.approx(math.sqrt(2) / math.pi)
    # no lateral speed: sin(atan(inf)) = 1
    assert speed_model.k_from_lateral_speed(0.03, np.zeros(50)) == pytest.approx(1 / math.pi)


def test_k_from_geometry_falls_as_v_open_rises(board):
    ks = [speed_model.k_from_geometry(board, v) for v in (0.01, 0.03, 0.1)]
    assert all(math.isfinite(k) and k > 1 / math.pi for k in ks)
    assert ks[0] > ks[1] > ks[2]


def test_slip_angles_from_trajectories_by_hand():
    t = np.arange(4.0)[:, None]
    back = np.concatenate([0 * t, -0.01 * t], axis=1)           # heading +y, toe slips backward
    assert np.allclose(speed_model.slip_angles_from_trajectories(back, math.pi / 2), 0.0)
    right = np.concatenate([0.01 * t, 0 * t], axis=1)           # slips right: friction to the left
    assert np.allclose(speed_model.slip_angles_from_trajectories(right, math.pi / 2), math.pi / 2)
    fwd_x = np.concatenate([0.01 * t, 0 * t], axis=1)           # heading +x, slips forward: pure drag
    assert np.allclose(np.abs(speed_model.slip_angles_from_trajectories(fwd_x, 0.0)), math.pi)
    stance = np.array([True, True, False, True])                # only the step 0 -> 1 has both ends down
    assert speed_model.slip_angles_from_trajectories(back, math.pi / 2, stance).shape == (1,)


def test_slip_distribution_keeps_the_mean_cosine():
    a = np.radians([10.0, 20.0, -100.0, 170.0, 175.0])
    beta, pr = speed_model.slip_distribution(a, bins=36)
    assert pr.sum() == pytest.approx(1.0)
    assert np.sum(pr * np.cos(beta)) == pytest.approx(np.mean(np.cos(a)), abs=1e-12)
    k = np.argmax(pr)                                            # the 10..20 deg bin: two samples
    assert math.cos(beta[k]) == pytest.approx((math.cos(a[0]) + math.cos(a[1])) / 2, abs=1e-12)


def test_default_slip_distribution_is_a_steady_state(board):
    beta, pr, v_open = speed_model.flat_ground_slip(board)
    assert v_open > 0 and pr.sum() == pytest.approx(1.0)
    assert abs(np.sum(pr * np.cos(beta))) < 1e-9
    k = speed_model.k_from_geometry(board, v_open)
    band = speed_model.speed_band(beta, pr, np.array([0.0, 1.0]), k)
    assert band.speed_low[1] == pytest.approx(1.0, abs=1e-8) == band.speed_high[1]
    assert band.speed_low[0] == pytest.approx(max(0.0, 1 - k), abs=1e-12)


def test_load_slip_angles_file(tmp_path):
    f = tmp_path / "slip.csv"
    f.write_text("# slip angles, degrees\n0\n\n90,\n-180\n")
    assert np.allclose(speed_model.load_slip_angles_deg(f), np.radians([0.0, 90.0, -180.0]))
    f.write_text("0\nten\n")
    with pytest.raises(ValueError, match=":2:"):
        speed_model.load_slip_angles_deg(f)


def test_bench_prints_figures():
    lines = bench_models.bench()
    assert lines and all(isinstance(s, str) and "ms" in s for s in lines)


# ---------------------------------------------------------------- CLI
def _run(argv, capsys):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    model_cmd.register(sub)
    args = p.parse_args(argv)
    rc = args.func(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_gamma_table_is_finite(capsys):
    rc, out, _ = _run(["model", "gamma", "--board", "centipede12", "--rg", "0,0.17,0.32",
                       "--a-v-deg", "0,10,20,30,40,50"], capsys)
    assert rc == 0
    rows = [line.split() for line in out.splitlines() if line.strip() and line.split()[0][0].isdigit()]
    assert len(rows) == 18
    assert all(math.isfinite(float(v)) for r in rows for v in r)
    assert float(rows[0][2]) == 1.0                               # R_g 0, A_v 0


def test_cli_gamma_json(capsys, model):
    rc, out, _ = _run(["model", "gamma", "--rg", "0.32", "--a-v-deg", "0,30", "--json"], capsys)
    data = json.loads(out)
    assert rc == 0 and len(data["rows"]) == 2
    assert data["rows"][1]["gamma"] == pytest.approx(float(model.gamma(0.32, math.radians(30))))


def test_cli_speed_default_distribution(capsys):
    rc, out, _ = _run(["model", "speed", "--gamma", "0.2,0.5,0.8,1"], capsys)
    assert rc == 0
    rows = [line.split() for line in out.splitlines() if line.strip() and line.split()[0][0].isdigit()]
    assert len(rows) == 4 and all(math.isfinite(float(v)) for r in rows for v in r)
    rc, out, _ = _run(["model", "speed", "--gamma", "0,1", "--json"], capsys)
    data = json.loads(out)
    assert data["rows"][1]["speed_low"] == pytest.approx(1.0, abs=1e-8)
    assert data["rows"][0]["speed_high"] == pytest.approx(max(0.0, 1 - data["k"]), abs=1e-12)


def test_cli_speed_with_slip_file_and_k(tmp_path, capsys):
    f = tmp_path / "slip.csv"
    f.write_text("0\n90\n90\n180\n")            # the three-bin case: 0.25, 0.5, 0.25
    rc, out, _ = _run(["model", "speed", "--gamma", "0.5", "--slip-file", str(f), "--k", "0.8", "--json"], capsys)
    row = json.loads(out)["rows"][0]
    assert rc == 0
    assert row["friction_low"] == pytest.approx(-0.75, abs=1e-9) and row["friction_high"] == pytest.approx(-0.25, abs=1e-9)
    assert row["speed_high"] == pytest.approx(1 - 0.8 * 0.25, abs=1e-9)


def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys):
    rc, out, err = _run(["model", "gamma", "--board", "no_such_board"], capsys)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    bad = tmp_path / "bad.csv"
    bad.write_text("x\n")
    rc, _, err = _run(["model", "speed", "--slip-file", str(bad)], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as refused:           # refused at parse time: a ratio is 0..1
        _run(["model", "speed", "--gamma", "1.5"], capsys)
    assert refused.value.code == 2 and "--gamma" in capsys.readouterr().err
