"""Tracking monitor: a servo off the path its goals set at its no-load speed is a fault;
one that travels a goal jump at its real speed is not."""
import math

import pytest

from polypod import boards
from polypod.firmware.safety import TrackingFault, TrackingMonitor

LIFT = 4 * 0 + 3          # leg_lift_1: an AX-12A, 354 deg/s
DT = 0.01


def run(monitor, speed_deg_s, ticks=100, jump_deg=120.0):
    """The lift goal jumps from -60 to +60 deg at t = 0; the servo moves at `speed_deg_s`."""
    goals = [0.0] * 24
    present = [0.0] * 24
    goals[LIFT] = present[LIFT] = math.radians(-60)
    monitor.check(0.0, goals, present)
    goals[LIFT] = math.radians(-60 + jump_deg)
    for k in range(1, ticks + 1):
        step = math.radians(speed_deg_s) * DT
        present[LIFT] = min(goals[LIFT], present[LIFT] + step)
        monitor.check(k * DT, goals, present)


def strict_board():
    return boards.load_board("centipede12", ["safety.tracking_time_s=0.1", "safety.tracking_error_deg=20"])


def test_a_goal_jump_travelled_at_the_servos_speed_is_no_fault():
    m = TrackingMonitor(strict_board())
    run(m, speed_deg_s=354.0)     # 0.34 s of travel, 0.1 s allowed: fine
    # the expected angle went up the 354 deg/s path to the goal (+60), and the servo never lagged
    assert math.degrees(m.expected[LIFT]) == pytest.approx(60.0)
    assert m.since[LIFT] is None
    # the same servo 3 times slower is off that path: what the monitor watches is the speed
    slow = TrackingMonitor(strict_board())
    with pytest.raises(TrackingFault):
        run(slow, speed_deg_s=354.0 / 3)


def test_a_servo_slower_than_its_rating_is_a_fault():
    # at 118 deg/s the servo falls 20 deg behind the 354 deg/s path after 0.085 s, and
    # stays behind until the path reaches the goal (0.34 s): more than 0.1 s
    with pytest.raises(TrackingFault) as e:
        run(TrackingMonitor(strict_board()), speed_deg_s=118.0)
    assert e.value.joint == "leg_lift_1" and "leg_lift_1" in str(e.value)


def test_a_stopped_servo_is_a_fault_after_the_time_allowed():
    m = TrackingMonitor(strict_board())
    with pytest.raises(TrackingFault) as e:
        run(m, speed_deg_s=0.0)
    # 20 deg of path at 354 deg/s: 0.057 s (tick 6); then > 0.1 s more: tick 17
    assert "for 0.11 s" in str(e.value)


def test_unread_joints_keep_their_state_and_goals_are_clamped():
    b = strict_board()
    m = TrackingMonitor(b)
    goals = [0.0] * 24
    goals[LIFT] = math.radians(120)                 # beyond max_deg 75: the servo is sent to 75
    present = [0.0] * 24
    m.check(0.0, goals, present)
    for k in range(1, 60):
        present = [0.0] * 24
        present[LIFT] = min(math.radians(75), math.radians(354) * DT * k)
        m.check(k * DT, goals, present if k % 12 == 0 else [None] * 24)   # read once every 12 ticks
    # the goal was clamped to 75 deg: the expected angle stopped there (unclamped it would be 120,
    # and the servo, stopped at 75, would be a fault), and every unread joint kept its state
    assert math.degrees(m.expected[LIFT]) == pytest.approx(75.0)
    assert m.since[LIFT] is None
    assert m.expected[:LIFT] == [0.0] * LIFT and all(s is None for s in m.since)
