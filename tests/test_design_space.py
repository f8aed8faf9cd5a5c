"""The design space (polypod.lab.design_space), the sample study's statistics and
successive halving (polypod.lab.sample_study) and the identification criteria
(polypod.lab.identify), computed by hand on synthetic study rows."""
import math
from dataclasses import replace

import pytest

from polypod.lab import identify, sample_study
from polypod.lab.design_space import (DesignSpaceError, distance, draw, from_unit, infeasible, landings, load_space,
                                      to_unit)

PAPER_QUANTITIES = ("h_l1_m", "h_l2_m", "d_l_m", "h_l_m", "belly_clearance_m", "segment_length_m", "module_mass_kg",
                    "leg_mass_kg", "toe_friction", "body_friction", "toe_full_load_frac", "threshold_counts",
                    "lift_band_preload_frac", "knee_preload_nm", "knee_stiffness_nm_per_rad", "vertical_phase_deg")


def test_shipped_space_loads_and_every_range_has_a_source():
    space = load_space()
    assert set(PAPER_QUANTITIES) <= set(space.names)
    for p in space.params:
        assert p.lo < p.hi and p.lo <= p.default <= p.hi, p.name
        assert len(p.source) > 20, p.name
    # the shipped robot is buildable, and landing its own values changes nothing
    assert infeasible(space, space.defaults()) == ""
    from polypod.boards import load_board
    from polypod.sim.physics_params import DEFAULT
    over, changes = landings(space, space.defaults(), "physics")
    assert load_board(space.board, over).geometry == load_board(space.board).geometry
    assert replace(DEFAULT, **dict(changes)) == DEFAULT


def _space_file(tmp_path, body: str, extra: str = ""):
    p = tmp_path / "space.toml"
    p.write_text('[space]\nboard = "centipede8"\n' + extra + body)
    return p


GOOD = '[param.h_l_m]\nlo = 0.005\nhi = 0.03\nlands = "board:geometry.h_l_m"\nsource = "a source long enough"\n'


@pytest.mark.parametrize("body, key", [
    (GOOD.replace('source = "a source long enough"\n', ""), "param.h_l_m.source"),
    (GOOD.replace("hi = 0.03", "hi = 0.004"), "param.h_l_m"),                         # lo >= hi
    (GOOD.replace("hi = 0.03", "hi = 0.01"), "the shipped value 0.02"),               # default outside
    (GOOD.replace("board:geometry.h_l_m", "physics:no_such_field"), "param.h_l_m.lands"),
    (GOOD.replace("board:geometry.h_l_m", "board:geometry.nope_m"), "param.h_l_m.lands"),
    (GOOD.replace("board:", "servo:"), "param.h_l_m.lands"),
    (GOOD + 'scale = "log"\n' + "colour = 1\n", "param.h_l_m.colour"),
])
def test_bad_space_is_one_line_naming_file_and_key(tmp_path, body, key):
    path = _space_file(tmp_path, body)
    with pytest.raises(DesignSpaceError) as e:
        load_space(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg and key in msg


def test_infeasible_robots_are_named_not_built(tmp_path):
    space = load_space()
    d = space.defaults()
    assert "belly" in infeasible(space, dict(d, belly_clearance_m=0.05, h_l1_m=0.03, h_l2_m=0.03))
    assert "behind its segment" in infeasible(space, dict(d, d_l_m=0.09, segment_length_m=0.08))
    assert "paper: 7 cm" in infeasible(space, dict(d, h_l1_m=0.03, h_l2_m=0.03))     # 6 cm legs: tip too low


def test_threshold_lands_as_the_equivalent_full_load():
    from polypod.sim.counts import ToeCounts
    space = load_space()
    robot = dict(space.defaults(), threshold_counts=100.0, toe_full_load_frac=0.5)
    _over, phys = landings(space, robot, "physics")
    assert dict(phys)["toe_full_load_frac"] == pytest.approx(0.5 * (220 - 100) / (220 - 50), rel=1e-5)
    _over, kin = landings(space, robot, "kinematic")
    assert dict(kin)["toe_full_load_fraction"] == pytest.approx(0.5 * 120 / 170, rel=1e-5)
    assert "knee_preload_nm" not in dict(kin)          # no kinematic landing: physics only
    # the load at which a toe with full load F and threshold 100 reads 100 counts reads 50
    # (the board's threshold) with the landed full load: the same contact decision
    toe, weight = ToeCounts(220.0, 3.0, 0.0, seed=0), 3.3
    load = next(x / 1000 for x in range(1, 10000) if toe.level(x / 1000, 0.5 * weight) <= 100.0)
    assert toe.level(load, dict(phys)["toe_full_load_frac"] * weight) == pytest.approx(50.0, abs=0.5)


@pytest.mark.slow
def test_draws_are_seeded_in_range_and_invertible():
    space = load_space()
    a, b, c = draw(space, 8, seed=3), draw(space, 8, seed=3), draw(space, 8, seed=4)
    assert a == b and a != c
    for r in a:
        for p in space.params:
            assert p.lo <= r[p.name] <= p.hi
        assert from_unit(space, to_unit(space, r)) == pytest.approx(r, rel=1e-5)
    assert distance(space, a[0], a[0]) == 0.0
    lo = {p.name: p.lo for p in space.params}
    hi = {p.name: p.hi for p in space.params}
    assert distance(space, lo, hi) == pytest.approx(math.sqrt(len(space.params)))


# ---------------------------------------------------------------- statistics by hand
def rows_of(robot: int, table: dict) -> list[dict]:
    """table: {(terrain, a_v): [(speed, gamma) per seed]}."""
    return [{"robot": robot, "terrain": t, "a_v_deg": a, "seed": s, "speed_blc": v, "gamma": g, "stalls": 0}
            for (t, a), vals in table.items() for s, (v, g) in enumerate(vals)]


ROUGH = {("rugose:0.32", 0.0): [(0.10, 0.40), (0.20, 0.50)],
         ("rugose:0.32", 20.0): [(0.13, 0.50), (0.22, 0.55)],
         ("rugose:0.32", 40.0): [(0.12, 0.45), (0.18, 0.60)],
         ("flat", 0.0): [(0.50, 0.80)], ("flat", 20.0): [(0.45, 0.70)], ("flat", 40.0): [(0.40, 0.60)]}


def test_terrain_statistics_by_hand():
    st = sample_study.summarise(rows_of(0, ROUGH))[0]
    r = st["rugose:0.32"]
    assert r["seeds"] == 2
    assert r["speed"]["0"] == pytest.approx([0.15, 0.05])
    # A_v 20: paired differences 0.03, 0.02 -> mean 0.025, SE 0.005; over the mean at 0 (0.15)
    assert r["speed_gain"]["20"] == pytest.approx([0.025 / 0.15, 0.005 / 0.15])
    # A_v 40: differences +0.02, -0.02 -> 0 +- 0.02
    assert r["speed_gain"]["40"] == pytest.approx([0.0, 0.02 / 0.15], abs=1e-12)
    assert r["best_a_v_deg"] == 20.0 and r["speed_gain_best"] == r["speed_gain"]["20"]
    # gamma at 20: differences 0.10, 0.05 -> 0.075 +- 0.025, over 0.45
    assert r["gamma_gain_best"] == pytest.approx([0.075 / 0.45, 0.025 / 0.45])
    # slopes per seed over (0, 20, 40): 1.0 / 800 and 2.0 / 800
    assert r["dgamma_dav_per_deg"] == pytest.approx([0.001875, 0.000625])
    f = st["flat"]
    assert f["speed_gain_best"][0] == pytest.approx(-0.1) and math.isnan(f["speed_gain_best"][1])
    assert f["dgamma_dav_per_deg"][0] == pytest.approx(-0.005)


def test_unpaired_seeds_are_left_out():
    rows = rows_of(0, ROUGH) + [{"robot": 0, "terrain": "rugose:0.32", "a_v_deg": 0.0, "seed": 7,
                                 "speed_blc": 9.0, "gamma": 0.9, "stalls": 0}]
    assert sample_study.summarise(rows)[0]["rugose:0.32"]["speed"]["0"] == pytest.approx([0.15, 0.05])


def obs(statistic, terrain, value, tolerance, sense="within", a_v_deg="best", reference="flat"):
    return {"statistic": statistic, "terrain": terrain, "a_v_deg": a_v_deg, "value": value, "tolerance": tolerance,
            "sense": sense, "reference": reference, "source": "test"}


def test_consistency_criteria_by_hand():
    st = sample_study.summarise(rows_of(0, ROUGH))[0]
    o1 = obs("speed_gain", "rugose:0.32", 0.20, 0.05)
    # |0.1667 - 0.2| / (0.05 + 2 x 0.0333)
    assert identify.miss(st, o1) == pytest.approx((0.2 - 0.025 / 0.15) / (0.05 + 2 * 0.005 / 0.15))
    o2 = obs("gamma_change_with_rugosity", "rugose:0.32", -0.40, 0.02, "at_most", a_v_deg=0.0)
    # gamma 0.45 +- 0.05 on R_g 0.32 against 0.80 (one run, no SE) on flat: -0.35 +- 0.05
    assert identify.statistic(st, o2) == pytest.approx((-0.35, 0.05))
    assert identify.miss(st, o2) == pytest.approx(0.05 / (0.02 + 0.1))
    o3 = obs("speed_gain", "flat", 0.0, 0.02, "at_most", a_v_deg=40.0)     # -0.2: on the good side
    assert identify.miss(st, o3) == 0.0
    o4 = obs("gamma", "rugose:0.32", 0.30, 0.05, "at_least", a_v_deg=40.0)  # 0.525 >= 0.30
    assert identify.miss(st, o4) == 0.0
    o5 = obs("dgamma_dav", "rugose:0.32", 0.0, 0.0005, "at_most")
    assert identify.miss(st, o5) == pytest.approx(0.001875 / (0.0005 + 2 * 0.000625))
    targets = [o1, o2, o3, o4]
    assert identify.consistent(st, targets)
    assert not identify.consistent(st, targets + [o5])
    assert identify.discrepancy(st, [o1, o2]) == pytest.approx(
        math.sqrt((identify.miss(st, o1) ** 2 + identify.miss(st, o2) ** 2) / 2))
    assert identify.miss(st, obs("gamma", "rugose:0.17", 0.5, 0.1, a_v_deg=0.0)) == math.inf   # not walked


def test_judge_ranks_and_picks_the_consistent_robot_nearest_the_default():
    space = load_space()
    d = space.defaults()
    far = dict(d, h_l_m=0.003)
    near = dict(d, h_l_m=0.018)
    bad = {("rugose:0.32", a): [(0.1, 0.4), (0.1, 0.41)] for a in (0.0, 20.0, 40.0)}
    st = {"robots": [{"robot": 0, "params": far, "feasible": True, "reason": ""},
                     {"robot": 1, "params": near, "feasible": True, "reason": ""},
                     {"robot": 2, "params": d, "feasible": True, "reason": ""},
                     {"robot": 3, "params": d, "feasible": False, "reason": "x"}],
          "summary": sample_study.summarise(rows_of(0, ROUGH) + rows_of(1, ROUGH) + rows_of(2, bad))}
    res = identify.judge(st, space, [obs("speed_gain", "rugose:0.32", 0.20, 0.05)])
    assert res["consistent"] == [0, 1]
    assert res["nearest_to_default"]["robot"] == 1
    # how to walk it: the board overrides and physics parameters of a trial
    assert "geometry.h_l_m=0.018" in res["nearest_to_default"]["landings"]["overrides"]
    assert res["nearest_to_default"]["landings"]["physics_params"]["toe_friction"] == 0.5
    assert [r["robot"] for r in res["ranked"]] == [0, 1, 2]
    assert (res["drawn"], res["feasible"], res["walked"]) == (4, 3, 3)


def test_spearman_and_stump_by_hand():
    assert sample_study.ranks([3.0, 1.0, 3.0, 2.0]) == [3.5, 1.0, 3.5, 2.0]
    assert sample_study.spearman([1, 2, 3, 4], [10, 20, 40, 30]) == pytest.approx(0.8)
    assert math.isnan(sample_study.spearman([1, 2, 3], [5, 5, 5]))
    s = sample_study.stump([4.0, 1.0, 3.0, 2.0], [True, False, True, False])
    assert s == {"threshold": 2.5, "above": True, "accuracy": 1.0}
    s = sample_study.stump([1.0, 2.0, 3.0, 4.0], [True, True, False, False])
    assert s == {"threshold": 2.5, "above": False, "accuracy": 1.0}
    s = sample_study.stump([1.0, 2.0, 3.0, 4.0], [True, True, False, True])   # no split beats "always True"
    assert math.isnan(s["threshold"]) and s["above"] is True and s["accuracy"] == 0.75


# ---------------------------------------------------------------- successive halving, on a fake runner
def fake_run(calls):
    """Outcomes from a formula: the robot's vertical phase sets how the wave acts on rough ground."""
    from polypod.lab.trials import Outcome

    def run(trials, stage):
        calls.append((stage, list(trials)))
        out = []
        for t in trials:
            phase = float(next(o for o in t.overrides if o.startswith("gait.vertical_phase_deg")).split("=")[1])
            a = float(t.controller.split(":")[1])
            rough = t.terrain != "flat"
            g = 0.5 + (phase / 180.0 * a / 100.0 if rough else -a / 200.0) + 0.001 * t.seed
            out.append(Outcome(t, 0.1 + 0.1 * g, g, a))
        return out
    return run


def test_successive_halving_keeps_the_promising_half_on_more_seeds():
    space = load_space()
    d = space.defaults()
    robots = [dict(d, vertical_phase_deg=p) for p in (-90.0, 60.0, 150.0, -20.0)] + [dict(d, d_l_m=0.15)]
    calls = []
    st = sample_study.study(space, robots, fake_run(calls), seeds=2, cycles=1, sim="kinematic", rounds=1)
    assert st["robots"][4]["feasible"] is False                 # d_l beyond the segment: recorded, not walked
    assert st["rounds"] == [[0, 1, 2, 3], [1, 2]]               # gamma rises with A_v for phases > 0
    screen, refine = (c[1] for c in calls)
    assert len(screen) == 4 * 3 * (1 + 2 + 2)                   # flat once, two rough terrains x 2 seeds
    assert len(refine) == 2 * 3 * 2 * 2                         # seeds 2 and 3 on the rough terrains only
    assert {t.seed for t in refine} == {2, 3} and all(t.terrain != "flat" for t in refine)
    s = st["summary"]
    assert s[2]["rugose:0.32"]["seeds"] == 4 and s[0]["rugose:0.32"]["seeds"] == 2
    # paired seeds: the same seeds at every A_v of a robot
    for rnd in (screen, refine):
        by = {}
        for t in rnd:
            by.setdefault((t.overrides, t.terrain), set()).add((t.controller, t.seed))
        for pairs in by.values():
            assert len(pairs) == 3 * len({s for _c, s in pairs})
    dec = sample_study.deciders(st)
    assert dec["stump"]["vertical_phase_deg"]["accuracy"] == 1.0
    assert dec["spearman"]["dgamma_dav_per_deg rugose:0.32"]["vertical_phase_deg"] == pytest.approx(1.0)


def test_targets_file_errors_are_one_line(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text('[[observation]]\nstatistic = "speed_gain"\nterrain = "rugose:0.32"\nvalue = 0.2\n'
                 'tolerance = 0\nsource = "x"\n')
    with pytest.raises(DesignSpaceError, match=r"t.toml: observation 1.tolerance: .*> 0"):
        identify.load_targets(p)
    p.write_text('[[observation]]\nstatistic = "speed_gain"\nterrain = "rugose:0.32"\na_v_deg = 30\n'
                 'value = 0.2\ntolerance = 0.1\nsource = "x"\n')
    with pytest.raises(DesignSpaceError, match=r"a_v_deg: 30 is not on the study's A_v grid"):
        identify.load_targets(p, (0.0, 20.0, 40.0))


def test_paper_targets_are_open_loop_only():
    targets = identify.load_targets(identify.PAPER_TARGETS, sample_study.A_V_DEG)
    assert identify.terrains_of(targets) == ["flat", "rugose:0.17", "rugose:0.32"]
    text = identify.PAPER_TARGETS.read_text().lower()
    body = text.split("[[observation]]", 1)[1]
    assert "feedback" not in body and "k_p" not in body
    gains = {(o["statistic"], o["terrain"]): o["value"] for o in targets if o["a_v_deg"] == "best"}
    assert gains == {("speed_gain", "rugose:0.17"): 0.30, ("speed_gain", "rugose:0.32"): 0.20,
                     ("gamma_gain", "rugose:0.17"): 0.25, ("gamma_gain", "rugose:0.32"): 0.18}
