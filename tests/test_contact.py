"""Contact ratio on known contact maps (paper, "Contact ratio gamma")."""
import pytest

from polypod.firmware.contact import ContactRatio, StuckDetector
from polypod.hal.interfaces import CONTACT as C, NO_CONTACT as N, UNKNOWN as U


def feed(cr, rows):
    """rows: (stance tuple, state tuple)."""
    for k, (stance, states) in enumerate(rows):
        cr.add(list(stance), list(states), k / len(rows))


def test_gamma_pooled_over_legs_ignores_swing():
    cr = ContactRatio(2, stuck_transitions=100, slots_per_update=2)
    # leg 0: 4 stance samples, 3 in contact; leg 1: 2 stance samples, 1 in contact;
    # contact during swing (last rows) is ignored
    feed(cr, [((1, 1), (C, C)), ((1, 1), (C, N)), ((1, 0), (C, C)), ((1, 0), (N, C)), ((0, 0), (C, C))])
    cr.close_slot()
    feed(cr, [((0, 0), (C, C))])
    cr.close_slot()
    assert cr.update_gamma() == pytest.approx(4 / 6)
    s = cr.cycle_summary()
    assert s["gamma"] == pytest.approx(4 / 6)
    assert s["per_leg"] == pytest.approx([3 / 4, 1 / 2])


def test_unknown_samples_are_left_out():
    cr = ContactRatio(2, 100)
    # leg 1 unknown on two stance samples: only its known stance sample counts
    feed(cr, [((1, 1), (C, U)), ((1, 1), (N, U)), ((1, 1), (C, C))])
    cr.close_slot()
    cr.close_slot()
    assert cr.update_gamma() == pytest.approx(3 / 4)   # (2 + 1) / (3 + 1)


def test_no_valid_sample_has_no_gamma():
    cr = ContactRatio(3, 100)
    feed(cr, [((1, 1, 1), (U, U, U))] * 5 + [((0, 0, 0), (C, C, C))])
    cr.close_slot()
    cr.close_slot()
    assert cr.update_gamma() is None
    assert cr.cycle_summary()["gamma"] is None


def test_half_cycle_window_uses_last_slot_only():
    cr = ContactRatio(1, 100, slots_per_update=1)
    feed(cr, [((1,), (N,))] * 4)
    cr.close_slot()
    feed(cr, [((1,), (C,))] * 4)
    cr.close_slot()
    assert cr.update_gamma() == 1.0                         # the last half cycle
    assert cr.cycle_summary()["gamma"] == pytest.approx(0.5)  # the whole cycle


def test_stuck_electrode_found_and_excluded():
    det = StuckDetector(2, limit=4)
    # leg 0 follows the pattern; leg 1 reads contact whatever the gait does
    for k in range(40):
        stance = (k // 5) % 2 == 0
        det.add([stance, stance], [C if stance else N, C])
    assert det.faulty == {1}
    # once it changes again it is trusted again
    det.add([True, True], [C, N])
    assert det.faulty == set()


def test_faulty_leg_left_out_of_gamma():
    cr = ContactRatio(2, stuck_transitions=2)
    rows = []
    for k in range(30):
        stance = (k // 5) % 2 == 0
        rows.append(((stance, stance), (C if stance else N, N)))   # leg 1 stuck off
    feed(cr, rows)
    cr.close_slot()
    cr.close_slot()
    assert cr.stuck.faulty == {1}
    assert cr.update_gamma() == 1.0


def test_contact_map_bins():
    cr = ContactRatio(1, 100)
    for k in range(96):        # 2 samples per bin; contact in the first half of the cycle
        cr.add([True], [C if k < 48 else N], k / 96)
    row = cr.cycle_summary()["contact_map"][0]
    assert row == "1" * 24 + "0" * 24


def test_a_window_with_too_few_known_samples_has_no_gamma():
    cr = ContactRatio(2, 100)
    # 10 stance samples per leg; both legs known on 4 of them (40 % < MIN_VALID_SHARE = 50 %)
    feed(cr, [((1, 1), (C, C))] * 4 + [((1, 1), (U, U))] * 6)
    cr.close_slot()
    cr.close_slot()
    assert cr.update_gamma() is None
    s = cr.cycle_summary()
    assert s["gamma"] is None and s["valid_share"] == pytest.approx(0.4)
    # 5 of 10 known: exactly the share, gamma from those samples
    cr = ContactRatio(2, 100)
    feed(cr, [((1, 1), (C, N))] * 5 + [((1, 1), (U, U))] * 5)
    cr.close_slot()
    cr.close_slot()
    assert cr.update_gamma() == pytest.approx(0.5)
