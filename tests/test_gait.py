"""Gait equations against values computed by hand (firmware/CONVENTIONS.md, "Gait")."""
import math

import pytest

from polypod.firmware.gait import AmplitudeBlend, Gait, leg_angle

D30 = math.radians(30)


def deg(x):
    return math.degrees(x)


def test_leg_angle_continuous_at_stance_swing_boundaries():
    for duty in (0.5, 0.6, 0.75):
        b = 2 * math.pi * duty
        # touch-down (+Theta) at phase 0 and at the end of swing; lift-off (-Theta) at 2 pi D
        assert leg_angle(0.0, duty, D30) == pytest.approx(D30)
        assert leg_angle(b - 1e-9, duty, D30) == pytest.approx(-D30, abs=1e-6)
        assert leg_angle(b, duty, D30) == pytest.approx(-D30)
        assert leg_angle(2 * math.pi - 1e-9, duty, D30) == pytest.approx(D30, abs=1e-6)


def test_leg_angle_at_half_duty_is_theta_cos_phase():
    # D = 0.5: Theta cos(phi) in both pieces: phi = 2 pi/3 -> 30 cos(120 deg) = -15 deg
    assert deg(leg_angle(2 * math.pi / 3, 0.5, D30)) == pytest.approx(-15.0)
    assert deg(leg_angle(4 * math.pi / 3, 0.5, D30)) == pytest.approx(-15.0)
    # D = 0.75, stance phi = pi: 30 cos(pi / 1.5) = 30 cos(120 deg) = -15 deg
    assert deg(leg_angle(math.pi, 0.75, D30)) == pytest.approx(-15.0)


def test_first_module_at_t0_by_hand(board8):
    # N = 4, xi = 1: tau_c = 0 - (1/4 + 1/2) pi = -3 pi/4 -> phase 5 pi/4 (left swing)
    q, stance = Gait(board8).targets(0.0, math.radians(20))
    assert deg(q[0]) == pytest.approx(30.0)                         # body yaw 30 cos 0
    assert deg(q[1]) == pytest.approx(20.0)                         # pitch A_v cos 0
    assert deg(q[2]) == pytest.approx(-30 * math.cos(math.pi / 4))  # -21.213 deg
    assert deg(q[3]) == pytest.approx(60.0)                         # left leg swings: +L
    assert stance[0] is False and stance[4] is True                 # L1 swing, R1 stance


def test_right_leg_is_minus_left_at_half_duty(board12):
    g = Gait(board12)
    for t in (0.0, 0.37, 1.9, 4.4):
        q, _ = g.targets(t, 0.0)
        for i in range(1, 7):
            assert g.right_leg_angle(t, i) == pytest.approx(-q[4 * (i - 1) + 2])


def test_vertical_wave_twice_the_lateral_frequency(board12):
    g = Gait(board12)
    a = math.radians(40)
    T = board12.gait.period_s
    for t in (0.0, 0.8, 2.2):
        q0, _ = g.targets(t, a)
        q_half, _ = g.targets(t + T / 2, a)
        # half a period: lateral wave flips sign, vertical wave repeats
        assert q_half[0] == pytest.approx(-q0[0], abs=1e-12)
        assert q_half[1] == pytest.approx(q0[1], abs=1e-12)
    # module 2 at t = 0 (lag 2 pi / 6): pitch 40 cos(-2 pi / 3) = -20 deg, yaw 30 cos(-pi/3) = 15 deg
    q, _ = g.targets(0.0, a)
    assert deg(q[5]) == pytest.approx(-20.0)
    assert deg(q[4]) == pytest.approx(15.0)


def test_coordination_offset(board12):
    # tau_c = tau_b - (1/6 + 1/2) pi: module 1 touches down (leg at +Theta) when
    # tau_b = 2 pi/3, i.e. t = T/3 = 2 s; it lifts off half a period later
    g = Gait(board12)
    q, stance = g.targets(2.0, 0.0)
    assert deg(q[2]) == pytest.approx(30.0)
    assert stance[0] is True
    q, stance = g.targets(2.0 - 1e-6, 0.0)
    assert stance[0] is False
    q, _ = g.targets(5.0, 0.0)
    assert deg(q[2]) == pytest.approx(-30.0)


def test_lag_between_modules(board12):
    # module i repeats module 1 delayed by xi (i-1)/N of a period: 1 s per module here
    g = Gait(board12)
    for i in range(2, 7):
        for t in (0.3, 2.5):
            q1, s1 = g.targets(t, math.radians(10))
            qi, si = g.targets(t + (i - 1) * 1.0, math.radians(10))
            j = 4 * (i - 1)
            assert qi[j:j + 4] == pytest.approx(q1[0:4])
            assert si[i - 1] == s1[0] and si[6 + i - 1] == s1[6]


def test_lift_sides_follow_swinging_leg(board12):
    g = Gait(board12)
    for k in range(600):
        q, stance = g.targets(k * 0.01, 0.0)
        for i in range(6):
            lift = q[4 * i + 3]
            if not stance[i]:
                assert lift == pytest.approx(math.radians(60))   # left leg swings: CCW
            elif not stance[6 + i]:
                assert lift == pytest.approx(math.radians(-60))  # right leg swings: CW
            else:
                assert lift == 0.0


def test_vertical_phase_enters_inside_cosine(write_board):
    from polypod import boards
    path = write_board(lambda s: s.replace("vertical_phase_deg = 0.0", "vertical_phase_deg = 90.0"))
    g = Gait(boards.load_board(str(path)))
    q, _ = g.targets(0.0, math.radians(20))
    assert deg(q[1]) == pytest.approx(0.0, abs=1e-9)           # 20 cos(90 deg)
    assert deg(q[5]) == pytest.approx(20 * math.cos(-2 * math.pi / 3 + math.pi / 2))


@pytest.mark.parametrize("a0,a1", [(0, 40), (40, 0), (10, 50), (50, 10)])
def test_step_of_a_v_makes_no_jump(board12, a0, a1):
    """Through a step of A_v, no joint target changes between ticks by more than the
    gait's own largest change of that joint at the larger amplitude."""
    g, dt = Gait(board12), board12.loop.period_s
    blend = AmplitudeBlend(g.omega_rad_s, math.radians(a0), 0.0, math.radians(a0))
    prev = own_prev = None
    worst = [0.0] * 24
    own = [0.0] * 24
    for k in range(1500):
        t = k * dt
        if k == 250:
            blend.set_target(math.radians(a1))
        q, _ = g.targets(t, blend.step(dt))
        q_own, _ = g.targets(t, math.radians(max(a0, a1)))
        if prev is not None:
            for j in range(24):
                worst[j] = max(worst[j], abs(q[j] - prev[j]))
                own[j] = max(own[j], abs(q_own[j] - own_prev[j]))
        prev, own_prev = q, q_own
    for j in range(24):
        assert worst[j] <= own[j] * (1 + 1e-6) + 1e-12
    assert math.degrees(blend.value_rad) == pytest.approx(a1, abs=0.05)  # settled within 12 s
