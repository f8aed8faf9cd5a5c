"""The kinematic simulator behind the HAL: servos, chain geometry, the vertical model,
the friction balance, sensors, and walking with the paper's gait (driven by `Gait` in a
small 100 Hz loop here, since the firmware loop lives elsewhere)."""
import dataclasses
import functools
import math

import pytest

from polypod.boards import load_board
from polypod.sim.counts import counts_model
from polypod.firmware.gait import Gait
from polypod.hal.interfaces import CONTACT, NO_CONTACT
from polypod.sim.balance import balance_velocity
from polypod.sim.kinematic import KinematicParams, KinematicSim

BOARD = load_board("centipede12")
W_N = (0.30 + 2 * 0.02) * 9.81          # module + two legs, board masses: 3.3354 N
# The constants the hand computations below are worked out with, passed explicitly so that
# a new identification (sim_hal/kinematic_identified.toml) or toe-sensor estimate changes
# none of them: the values identified on 2026-12-16, and the paper's toe readings.
WORKED = KinematicParams(knee_hold_fraction=2.0, chain_sag_ratio=1.0, toe_deflection_m=0.008,
                         fold_force_fraction=0.15, belly_deflection_m=0.0005,
                         suspended_counts=220.0, grounded_counts=3.0, count_noise=1.5)
# ... and as they were hand-set before identification (polypod.lab.surrogate.PRIOR)
HAND_SET = dataclasses.replace(WORKED, knee_hold_fraction=1.0, toe_deflection_m=0.001)
DEG = math.pi / 180.0
YAW, PITCH, LEG_YAW, LIFT = range(4)    # role offsets: joint index 4 (i - 1) + role


def settle(sim, goals, seconds=1.0):
    sim.activate()
    sim.joints.write(goals)
    sim.clock.sleep_until(sim.clock.now_s() + seconds)


def goals_with(**angles_deg):
    """Neutral pose with some joints set, by name (e.g. leg_lift_1=60)."""
    g = [0.0] * 24
    for name, deg in angles_deg.items():
        g[BOARD.joint_names.index(name)] = deg * DEG
    return g


def head_frame(sim, xy):
    x0, y0, h = sim.truth().pose
    dx, dy = xy[0] - x0, xy[1] - y0
    return (math.cos(h) * dx + math.sin(h) * dy, -math.sin(h) * dx + math.cos(h) * dy)


# ---------------------------------------------------------------- servos and HAL
def test_starts_neutral_with_head_at_origin_heading_x():
    sim = KinematicSim(BOARD)
    assert sim.is_simulated and sim.clock.now_s() == 0.0
    assert sim.joints.read() == [0.0] * 24
    assert sim.truth().pose == (0.0, 0.0, 0.0)
    assert sim.odometry_m() == pytest.approx((-0.36, 0.0))     # centre half of 6 x 12 cm behind the head


def test_the_factory_builds_it_with_terrain_seed_and_pacing():
    from polypod.backends import build_hal
    sim = build_hal(BOARD, "kinematic", terrain="rugose:0.32", seed=3, realtime=True)
    assert isinstance(sim, KinematicSim) and sim.clock.realtime
    assert sim.terrain.rugosity_at(0.0) == 0.32 and sim.terrain.seed == 3


def test_servos_track_goals_at_their_no_load_speed():
    sim = KinematicSim(BOARD, params=KinematicParams(quantise_reads=False))
    sim.activate()
    goals = goals_with(leg_yaw_1=80.0, body_yaw_2=0.5 / DEG)     # leg_yaw limit is 45 deg
    sim.joints.write(goals)
    sim.clock.sleep_until(0.05)
    assert sim.joints.read()[2] == pytest.approx(354.0 * 0.05 * DEG)   # AX-12A: 17.7 deg
    assert sim.joints.read()[4] == pytest.approx(342.0 * 0.05 * DEG)   # XL430: 17.1 deg
    sim.clock.sleep_until(0.1)
    assert sim.joints.read()[2] == pytest.approx(35.4 * DEG)
    assert sim.joints.read()[4] == pytest.approx(0.5)                  # reached, no overshoot
    sim.clock.sleep_until(0.3)
    assert sim.joints.read()[2] == pytest.approx(45.0 * DEG)           # held at the joint limit


def test_reads_are_in_whole_servo_units():
    sim = KinematicSim(BOARD)
    settle(sim, goals_with(leg_yaw_1=35.4), seconds=0.5)
    # AX-12A: 1023 units over 300 deg; 35.4 deg is 120.7 units, read as 121
    assert sim.joints.read()[2] == pytest.approx(121 * 300.0 / 1023.0 * DEG)


def test_writes_do_not_move_before_activate_nor_after_deactivate():
    sim = KinematicSim(BOARD)
    sim.joints.write(goals_with(leg_yaw_1=30.0))
    sim.clock.sleep_until(1.0)
    assert sim.joints.read()[2] == 0.0
    sim.activate()
    sim.clock.sleep_until(1.05)
    sim.deactivate()
    held = sim.joints.read()[2]
    sim.clock.sleep_until(2.0)
    assert held > 0.0 and sim.joints.read()[2] == held


def test_write_of_the_wrong_length_is_refused():
    sim = KinematicSim(BOARD)
    with pytest.raises(ValueError, match="23 goals for 24 joints"):
        sim.joints.write([0.0] * 23)


# ---------------------------------------------------------------- geometry (head frame)
def test_leg_yaw_swings_left_toe_to_the_head_and_right_toe_to_the_tail():
    sim = KinematicSim(BOARD)
    settle(sim, goals_with(leg_yaw_1=30.0))
    toes = sim.truth().toe_m
    # pivot 6 cm behind joint 1, 6 cm out; upper link 4.5 cm: forward 4.5 sin 30, out 4.5 cos 30
    assert head_frame(sim, toes[0]) == pytest.approx((-0.0375, 0.0989711), abs=1e-6)   # L1
    assert head_frame(sim, toes[6]) == pytest.approx((-0.0825, -0.0989711), abs=1e-6)  # R1


def test_body_yaw_turns_the_module_behind_counter_clockwise():
    sim = KinematicSim(BOARD)
    settle(sim, goals_with(body_yaw_2=30.0))
    toes = sim.truth().toe_m
    # joint 2 at (-0.12, 0); module 2 along (cos 30, sin 30); pivot 6 cm behind it,
    # toes 10.5 cm out along the left normal (-sin 30, cos 30)
    assert head_frame(sim, toes[1]) == pytest.approx((-0.224462, 0.0609327), abs=1e-6)  # L2
    assert head_frame(sim, toes[7]) == pytest.approx((-0.119462, -0.120933), abs=1e-6)  # R2
    assert head_frame(sim, toes[0]) == pytest.approx((-0.06, 0.105), abs=1e-6)          # module 1 unmoved


def test_body_yaw_of_joint_one_moves_no_module():
    sim = KinematicSim(BOARD)
    settle(sim, goals_with(body_yaw_1=30.0))
    assert [head_frame(sim, t) for t in sim.truth().toe_m[:2]] == \
        [pytest.approx((-0.06, 0.105), abs=1e-9), pytest.approx((-0.18, 0.105), abs=1e-9)]


# ---------------------------------------------------------------- vertical model and sensors
def test_standing_on_flat_ground_every_toe_carries_half_a_module():
    sim = KinematicSim(BOARD, params=WORKED)
    truth, reading = sim.truth(), sim.contacts.read()
    # W = k_c y + 2 k_t y with k_c = W / (1 x 2 cm), k_t = W / 0.8 cm: each toe k_t y = W / 2.4
    assert truth.toe_load_n == pytest.approx([W_N / 2.4] * 12)
    assert truth.belly_load_n == (0.0,) * 6
    assert reading.states == [CONTACT] * 12
    # counts: 220 - 217 x load / (W / 2) = 39.2, plus noise of 1.5 counts
    assert all(31 <= c <= 48 for c in reading.counts)


def test_standing_with_the_hand_set_constants_every_toe_carries_half_a_module():
    sim = KinematicSim(BOARD, params=HAND_SET)
    truth, reading = sim.truth(), sim.contacts.read()
    # W = k_c y + 2 k_t y with k_c = W / 2 cm, k_t = W / 1 mm: each toe k_t y = W / 2.05
    assert truth.toe_load_n == pytest.approx([W_N / 2.05] * 12)
    # counts: 220 - 217 x load / (W / 2) = 8.3, plus noise of 1.5 counts
    assert all(0 <= c <= 20 for c in reading.counts)


@pytest.mark.parametrize("lift_deg, up, down", [(60.0, 0, 6), (-60.0, 6, 0)])
def test_lift_motor_raises_the_left_leg_positive_and_the_right_negative(lift_deg, up, down):
    sim = KinematicSim(BOARD, params=WORKED)
    settle(sim, goals_with(leg_lift_1=lift_deg), seconds=0.5)
    truth, reading = sim.truth(), sim.contacts.read()
    # toe rises h_l1 sin 60 + h_l2 (1 - cos 60) = 6.147 cm; the module sags W / (k_c + k_t),
    # k_c = W / 2 cm and k_t = W / 0.8 cm: 1 / 175 m
    assert truth.toe_m[up][2] == pytest.approx(0.0614711 - 1.0 / 175.0, abs=1e-6)
    assert not truth.toe_touching[up] and truth.toe_load_n[up] == 0.0
    assert truth.toe_load_n[down] == pytest.approx(W_N * 125.0 / 175.0)
    assert reading.states[up] == NO_CONTACT and reading.counts[up] > 200
    assert reading.states[down] == CONTACT
    # a lifted leg also reaches out: h_l1 cos 60 + h_l2 sin 60 beyond the 6 cm pivot
    side = 1.0 if up == 0 else -1.0
    assert head_frame(sim, truth.toe_m[up])[1] == pytest.approx(side * (0.06 + 0.0614711), abs=1e-6)


def test_a_joint_bent_down_raises_the_module_in_front_of_it():
    """The chain's own shape (polypod.sim.chain): joints 2 and 3 bent +20 and -20 deg put
    module 2 pitched down and modules 3-6 level, s sin 20 lower. The pivots, in units of
    -sin 20: 0, d_l, s, s, s, s = 0, 0.06, 0.12, 0.12, 0.12, 0.12; their least-squares line
    0.09 + 0.0222857 (i - 2.5) leaves module 1's pivot 0.0342857 sin 20 = 1.1726 cm ABOVE
    the line the chain rests on (Model 2 would have module 2 reach down d_l sin 20 = 2.05
    cm instead), its toes another h_l2 (1 - cos 0.0634) = 0.009 cm up by the line's tilt
    (atan(0.0222857 sin 20 / s)): 1.1817 cm in all."""
    sim = KinematicSim(BOARD, params=WORKED)
    settle(sim, goals_with(body_pitch_2=20.0, body_pitch_3=-20.0))
    truth = sim.truth()
    # both toes of module 1 then stand once it sags: W = k_c y + 2 k_t (y - 1.1817 cm)
    # with k_c = W / 2 cm, k_t = W / 0.8 cm: y = (1 + 250 x 0.011817) / 300
    assert truth.sag_m[0] == pytest.approx((1.0 + 250 * 0.0118170) / 300.0, abs=2e-7)
    assert truth.toe_load_n[0] == pytest.approx(125 * ((1.0 + 250 * 0.011817) / 300.0 - 0.011817) * W_N, rel=2e-3)
    assert truth.toe_load_n[0] < W_N / 2.4 < truth.toe_load_n[2]     # module 3 carries more than flat


# The support mechanisms, on a hand-built block or hole under R1 (the only toe of module 1
# down, L1 lifted): module 1's plane is the mean ground under R1, L2 and R2, so R1's ground
# lies 2/3 of the block's height from it.
def _r1_on(height_m, params=WORKED):
    from terrains import Blocks     # the tests' hand-built terrain
    sim = KinematicSim(BOARD, terrain=Blocks({(-1, -2): height_m}), params=params)   # R1's toe at (-0.06, -0.105)
    settle(sim, goals_with(leg_lift_1=60.0))
    return sim, sim.truth()


def test_over_a_hole_the_module_sinks_until_its_standing_toe_stands():
    sim, truth = _r1_on(-0.0225)
    # R1's ground 1.5 cm below the plane, within the 2 cm the chain lets the module down:
    # W = k_c y + k_t (y - 1.5 cm) with k_c = W / 2 cm, k_t = W / 0.8 cm
    assert truth.sag_m[0] == pytest.approx((1.0 + 125 * 0.015) / 175.0, abs=1e-7)
    assert truth.toe_load_n[6] == pytest.approx(125 * ((1.0 + 125 * 0.015) / 175.0 - 0.015) * W_N, rel=1e-4)
    assert truth.toe_touching[6] and truth.belly_load_n[0] == 0.0
    # a light touch (0.18 W): counts 220 - 217 x 0.357 = 143, above the threshold
    assert sim.contacts.read().states[6] == NO_CONTACT


def test_over_a_deeper_hole_the_module_hangs_on_the_chain_and_its_toe_in_the_air():
    sim, truth = _r1_on(-0.0375)
    # R1's ground 2.5 cm below the plane: the module hangs at 2 cm, the toe 0.5 cm above its ground
    assert truth.sag_m[0] == pytest.approx(0.02)
    assert truth.toe_m[6][2] == pytest.approx(-0.0375 + 0.005, abs=1e-7)
    assert not truth.toe_touching[6]
    assert sim.contacts.read().states[6] == NO_CONTACT


def test_on_a_block_a_knee_that_holds_2_w_holds_and_its_toe_lifts_the_module():
    sim, truth = _r1_on(0.0267114)
    # R1's ground 1.781 cm above the plane: W = k_c y + k_t (y + 1.781 cm) gives
    # y = -0.701 cm and a toe load of 1.350 W, below the 2 W the knee holds
    assert not truth.toe_folded[6] and truth.toe_touching[6]
    assert truth.sag_m[0] == pytest.approx((1.0 - 125 * 0.0178076) / 175.0, abs=1e-6)
    assert truth.toe_load_n[6] == pytest.approx(1.35027 * W_N, rel=1e-4)
    assert truth.belly_load_n[0] == 0.0
    assert sim.contacts.read().states[6] == CONTACT


def test_on_a_block_the_hand_set_knee_folds_which_reads_as_a_light_touch():
    sim, truth = _r1_on(0.0267114, HAND_SET)
    reading = sim.contacts.read()
    # to stand R1 would carry 1.8 W > W: it folds and leans with 0.15 W; the module hangs on
    # the chain with the rest, 0.85 W: 0.85 x 2 cm (its belly 4.4 cm up does not reach)
    assert truth.toe_folded[6] and truth.toe_touching[6]
    assert truth.toe_load_n[6] == pytest.approx(0.15 * W_N)
    assert truth.sag_m[0] == pytest.approx(0.017, abs=1e-7)
    assert truth.belly_load_n[0] == 0.0
    # counts 220 - 217 x 0.3 = 155: between grounded and suspended, above the threshold
    assert 140 < reading.counts[6] < 170 and reading.states[6] == NO_CONTACT


def test_rigid_legs_lift_the_module_instead_of_folding():
    sim, truth = _r1_on(0.0267114, HAND_SET.rigid_legs())
    # the toe holds: W = k_c y + k_t (y + 1.781 cm) gives y = -1.601 cm, toe load 1.8 W
    assert not truth.toe_folded[6]
    assert truth.sag_m[0] == pytest.approx((1.0 - 17.8076) / 1050.0, abs=1e-6)
    assert truth.toe_load_n[6] == pytest.approx(1.8004 * W_N, rel=1e-3)
    assert truth.belly_load_n[0] == 0.0
    assert sim.contacts.read().states[6] == CONTACT


def test_contact_uses_each_legs_calibrated_threshold():
    legs = tuple(dataclasses.replace(leg, threshold_counts=1 if leg.name == "L2" else 1000) for leg in BOARD.legs)
    sim = KinematicSim(dataclasses.replace(BOARD, legs=legs), params=WORKED)
    settle(sim, goals_with(leg_lift_3=60.0), seconds=0.5)
    states = sim.contacts.read().states
    assert states[1] == NO_CONTACT        # grounded (about 23 counts) but below a 1-count threshold
    assert states[2] == CONTACT           # L3 lifted (about 220) yet under 1000
    assert states[0] == CONTACT


# ---------------------------------------------------------------- friction balance
def test_two_equal_toes_one_retracting_move_the_body_at_half_its_speed():
    pts = [(-0.1, 0.0, -0.02, 0.0, 1.0), (-0.3, 0.0, 0.0, 0.0, 1.0)]
    vx, vy, w = balance_velocity(pts, (0.0, 0.0, 0.0), 1e-6, 0.5)
    assert (vx, vy, w) == pytest.approx((0.01, 0.0, 0.0), abs=1e-7)


def test_the_heavier_toe_sticks():
    # 3 (v - u) / sqrt((v - u)^2 + e^2) = -v / sqrt(v^2 + e^2): v = u - e / sqrt(8) to first order
    pts = [(-0.1, 0.0, -0.02, 0.0, 3.0), (-0.3, 0.0, 0.0, 0.0, 1.0)]
    vx, vy, w = balance_velocity(pts, (0.0, 0.0, 0.0), 1e-6, 0.5)
    assert vx == pytest.approx(0.0196470, abs=1e-6)
    assert (vy, w) == pytest.approx((0.0, 0.0), abs=1e-7)


def test_counter_rotating_points_turn_the_body_counter_clockwise():
    # points at y = +-0.1 m pushed +x and -x at 1 cm/s: omega z x r cancels both slips at 0.1 rad/s
    pts = [(0.0, 0.1, 0.01, 0.0, 1.0), (0.0, -0.1, -0.01, 0.0, 1.0)]
    vx, vy, w = balance_velocity(pts, (0.05, -0.02, -1.0), 1e-6, 0.5)
    assert (vx, vy, w) == pytest.approx((0.0, 0.0, 0.1), abs=1e-6)


# ---------------------------------------------------------------- walking with the gait
@functools.lru_cache(maxsize=None)
def walk(terrain="flat", seed=0, a_v_deg=0.0, cycles=3, shift_rad=0.0, board="centipede12", params=WORKED):
    """One warm-up cycle, then `cycles` measured: gamma pooled over legs (sensed contact
    in ideal stance) and the forward progress of each cycle in body lengths."""
    b = BOARD if board == "centipede12" else load_board(board)
    sim = KinematicSim(b, terrain=terrain, seed=seed, params=params)
    sim.activate()
    gait = Gait(b, coordination_shift_rad=shift_rad)
    dt, per_cycle = b.loop.period_s, round(gait.period_s / b.loop.period_s)
    out, stance = [0.0] * (4 * b.modules), [False] * (2 * b.modules)
    a_v, xs, trace = a_v_deg * DEG, [], []
    in_stance = contact = 0
    for k in range((cycles + 1) * per_cycle + 1):
        reading = sim.contacts.read()
        sim.joints.read()
        if k >= per_cycle:
            if k % per_cycle == 0:
                xs.append(sim.odometry_m()[0])
            for ideal, state in zip(stance, reading.states):   # stance of the targets in force
                in_stance += ideal
                contact += ideal and state == CONTACT
        gait.sample(k * dt, a_v, out, stance)
        sim.joints.write(out)
        trace.append((sim.odometry_m(), tuple(reading.counts)))
        sim.clock.sleep_until((k + 1) * dt)
    blc = [(x1 - x0) / b.body_length_m for x0, x1 in zip(xs, xs[1:])]
    return contact / in_stance, blc, trace


@pytest.mark.slow
def test_flat_ground_without_vertical_wave_keeps_contact_and_walks_steadily_forward():
    gamma, blc, _ = walk("flat")
    assert gamma >= 0.9
    assert len(blc) == 3 and min(blc) > 0.1
    assert max(blc) - min(blc) < 0.01        # the same progress every cycle


@pytest.mark.slow
def test_vertical_wave_keeps_flat_ground_contact_to_20_deg_and_lowers_it_at_50():
    # at 20 deg the chain's own shape moves a pivot by less than the 2 cm its module can sag
    # (chain_sag_ratio 1 x h_l), so every standing toe still stands (measured gamma 0.95, as
    # at 0); at 50 deg the crests of the body's wave lift their toes off (0.59)
    flat = walk("flat")[0]
    assert walk("flat", a_v_deg=20.0)[0] >= flat - 0.02
    assert walk("flat", a_v_deg=50.0)[0] < flat - 0.2


@pytest.mark.slow
def test_rugosity_lowers_contact_and_speed():
    seeds = (1, 2, 3)
    rough = [walk("rugose:0.32", seed=s) for s in seeds]
    gamma_flat, blc_flat, _ = walk("flat")
    assert sum(r[0] for r in rough) / len(seeds) < gamma_flat - 0.2
    assert sum(sum(r[1]) for r in rough) / (3 * len(seeds)) < 0.9 * sum(blc_flat) / 3


@pytest.mark.slow
def test_the_papers_coordination_walks_forward_faster_than_its_pi_shift():
    assert sum(walk("flat", shift_rad=math.pi)[1]) < sum(walk("flat")[1])


def test_the_eight_legged_robot_walks_forward_too():
    gamma, blc, _ = walk("flat", board="centipede8", cycles=2)
    assert gamma >= 0.9 and min(blc) > 0.1


@pytest.mark.slow
def test_the_same_seed_gives_the_same_run_and_another_seed_another():
    a = walk("rugose:0.32", seed=11, cycles=1)
    b = walk.__wrapped__("rugose:0.32", seed=11, cycles=1)     # a fresh run, not the cached one
    c = walk("rugose:0.32", seed=12, cycles=1)
    assert a[2] == b[2]
    assert a[2] != c[2]
    assert [counts for _, counts in a[2]] != [counts for _, counts in c[2]]


# ---------------------------------------------------------------- toe sensor
def test_both_simulators_start_from_the_boards_toe_sensor():
    from polypod.sim.physics_params import PhysicsParams
    k, p = KinematicParams(), PhysicsParams()
    assert (k.suspended_counts, k.grounded_counts, k.count_noise) == (None, None, None)
    assert (p.counts_suspended, p.counts_grounded, p.counts_noise) == (None, None, None)
    toe = counts_model(BOARD, 0)                       # the MPR121's: the paper's readings
    assert (toe.suspended, toe.span, toe.noise, toe.counts_max) == (220.0, 217.0, 1.5, 1023)
    fsr = counts_model(load_board("centipede12_fsr"), 0, noise=0.0)
    assert (fsr.level(0.0, 1.0), fsr.level(1.0, 1.0), fsr.noise, fsr.counts_max) == (40.0, 18000.0, 0.0, 32767)


def test_counts_fall_with_the_load_from_suspended_to_grounded_and_stay_in_ten_bits():
    toe = counts_model(BOARD, 0, noise=0.0)
    levels = [toe.level(0.01 * k, 1.0) for k in range(-20, 151)]         # -0.2 .. 1.5 of the full load
    assert all(a >= b for a, b in zip(levels, levels[1:]))
    assert levels[0] == levels[20] == 220.0                              # no load, or a pull: in the air
    assert levels[120] == levels[-1] == 3.0                              # pressed home at the full load
    assert len(set(levels[20:121])) == 101                               # and strictly between
    wild = counts_model(BOARD, 1, noise=1e4)
    reads = wild.read_all([0.0, 0.5, 2.0] * 300, 1.0)
    assert min(reads) == 0 and max(reads) == 1023                        # clipped to the chip's 10 bits


def test_counts_fall_monotonically_as_a_toe_lowers_onto_the_ground():
    sim = KinematicSim(BOARD, params=dataclasses.replace(WORKED, count_noise=0.0))
    counts = []
    for lift_deg in (60, 50, 40, 30, 20, *range(10, -1, -1)):         # L1 lowered to its stop, 1 deg a step
        settle(sim, goals_with(leg_lift_1=float(lift_deg)), seconds=0.3)
        counts.append(sim.contacts.read().counts[0])
    assert counts[0] == WORKED.suspended_counts                         # in the air
    assert all(a >= b for a, b in zip(counts, counts[1:]))
    touching = [c for c in counts if c < WORKED.suspended_counts]
    # once it touches, every degree lower presses it further: a strict fall over several steps
    assert len(touching) >= 4 and all(a > b for a, b in zip(touching, touching[1:]))
    assert counts[-1] < BOARD.legs[0].threshold_counts and sim.contacts.read().states[0] == CONTACT


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_lifted_toe_reads_above_any_threshold_a_calibration_would_write(seed):
    """What `polypod calibrate contacts` does, on the simulator: 20 readings of every toe
    lifted and 20 standing; the lifted minimum must clear the standing maximum by the
    separation it asks for, and the threshold sits a quarter of the way between. Fresh
    readings afterwards (new noise) still read lifted toes above it and standing ones
    below, and so does the boards' default threshold."""
    from polypod.boards import DEFAULT_THRESHOLD_COUNTS
    from polypod.boards.sensors import SENSORS
    from polypod.cli.calibrate import CONTACT_SAMPLES, THRESHOLD_FRACTION
    MIN_SEPARATION_COUNTS = SENSORS["mpr121"].min_separation_counts
    sim = KinematicSim(BOARD, seed=seed, params=WORKED)
    legs = range(12)

    def readings(lift_deg):     # +lift raises the left legs (0..5), -lift the right ones (6..11)
        settle(sim, [0.0, 0.0, 0.0, lift_deg * DEG] * 6, seconds=0.5)
        return [sim.contacts.read().counts for _ in range(CONTACT_SAMPLES)]

    def lifted_and_standing(left, right):
        return ([[r[k] for r in (left if k < 6 else right)] for k in legs],
                [[r[k] for r in (right if k < 6 else left)] for k in legs])
    lifted, standing = lifted_and_standing(readings(60.0), readings(-60.0))
    thresholds = []
    for up, down in zip(lifted, standing):
        assert min(up) - max(down) >= MIN_SEPARATION_COUNTS
        thresholds.append(max(down) + THRESHOLD_FRACTION * (min(up) - max(down)))
    lifted, standing = lifted_and_standing(readings(60.0), readings(-60.0))
    for k in legs:
        for th in (thresholds[k], DEFAULT_THRESHOLD_COUNTS):
            assert min(lifted[k]) > th > max(standing[k])
