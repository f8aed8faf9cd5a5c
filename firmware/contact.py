"""The contact ratio gamma (paper, "Contact ratio gamma") and stuck-electrode detection.

gamma = (samples with actual contact during ideal stance) / (ideal stance samples),
pooled over all legs. Contact during ideal swing is ignored. Legs whose state is
UNKNOWN at a sample contribute nothing for that sample; legs marked faulty are left
out of the pooled ratio. A window whose known stance samples are fewer than
MIN_VALID_SHARE of its ideal stance samples (sensors unplugged or failing) has no
gamma (None): the controller then holds A_v, and the cycle's gamma is left out of
the means.

Samples are kept in half-cycle slots, so a gait cycle (two slots) and the
controller's update window (`update_every_cycles` x 2 slots, 0.5 cycles allowed) are
sums of the same counts.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from polypod.hal.interfaces import CONTACT, UNKNOWN

MAP_BINS = 48  # contact-map resolution per cycle in telemetry (Fig. 4B / 11B style)
MIN_VALID_SHARE = 0.5   # below this share of known stance samples a window has no gamma


@dataclass
class Window:
    """Counts over some slots: per leg, ideal-stance samples with a known state, those
    with contact, and all ideal-stance samples (known or not)."""

    stance: list[int]
    contact: list[int]
    expected: list[int]

    def valid_share(self) -> float | None:
        e = sum(self.expected)
        return sum(self.stance) / e if e else None

    def gamma(self, faulty: set[int]) -> float | None:
        share = self.valid_share()
        if share is None or share < MIN_VALID_SHARE:
            return None
        s = sum(v for k, v in enumerate(self.stance) if k not in faulty)
        if s == 0:
            return None
        return sum(v for k, v in enumerate(self.contact) if k not in faulty) / s

    def per_leg(self) -> list[float | None]:
        return [c / s if s else None for s, c in zip(self.stance, self.contact)]


class StuckDetector:
    """An electrode whose known state does not change across `limit` ideal
    stance/swing transitions is stuck (faulty); it recovers when it changes again."""

    def __init__(self, n_legs: int, limit: int):
        self.limit = limit
        self.last_state = [UNKNOWN] * n_legs
        self.last_stance: list[bool | None] = [None] * n_legs
        self.transitions = [0] * n_legs
        self.faulty: set[int] = set()

    def add(self, stance: list[bool], states: list[int]) -> None:
        for k, st in enumerate(states):
            if self.last_stance[k] is not None and stance[k] != self.last_stance[k]:
                self.transitions[k] += 1
                if self.transitions[k] >= self.limit:
                    self.faulty.add(k)
            self.last_stance[k] = stance[k]
            if st == UNKNOWN:
                continue
            if st != self.last_state[k]:
                if self.last_state[k] != UNKNOWN:
                    self.transitions[k] = 0
                    self.faulty.discard(k)
                self.last_state[k] = st


class ContactRatio:
    """Accumulates samples tick by tick; closes half-cycle slots on request."""

    def __init__(self, n_legs: int, stuck_transitions: int, slots_per_update: int = 2):
        self.n = n_legs
        self.slots_per_update = slots_per_update
        self.stuck = StuckDetector(n_legs, stuck_transitions)
        self._slots: deque[Window] = deque(maxlen=max(2, slots_per_update))
        self._cur = Window([0] * n_legs, [0] * n_legs, [0] * n_legs)
        # contact map of the running cycle: per leg, per bin, [samples, contacts, known]
        self._map = [[0] * (3 * MAP_BINS) for _ in range(n_legs)]

    def add(self, stance: list[bool], states: list[int], cycle_fraction: float) -> None:
        """One tick: ideal stance and sensed state per leg, at this point of the cycle."""
        self.stuck.add(stance, states)
        cur_s, cur_c, cur_e = self._cur.stance, self._cur.contact, self._cur.expected
        b = 3 * min(MAP_BINS - 1, int(cycle_fraction * MAP_BINS))
        for k, st in enumerate(states):
            m = self._map[k]
            m[b] += 1
            if stance[k]:
                cur_e[k] += 1
            if st == UNKNOWN:
                continue
            m[b + 2] += 1
            if st == CONTACT:
                m[b + 1] += 1
            if stance[k]:
                cur_s[k] += 1
                if st == CONTACT:
                    cur_c[k] += 1

    def close_slot(self) -> None:
        self._slots.append(self._cur)
        self._cur = Window([0] * self.n, [0] * self.n, [0] * self.n)

    def _sum(self, slots: int) -> Window:
        recent = list(self._slots)[-slots:]
        return Window([sum(w.stance[k] for w in recent) for k in range(self.n)],
                      [sum(w.contact[k] for w in recent) for k in range(self.n)],
                      [sum(w.expected[k] for w in recent) for k in range(self.n)])

    def update_gamma(self) -> float | None:
        """gamma over the controller's update window (the last closed slots)."""
        return self._sum(self.slots_per_update).gamma(self.stuck.faulty)

    def cycle_summary(self) -> dict:
        """gamma, per-leg ratios and contact map of the last cycle (two slots); resets the map."""
        w = self._sum(2)
        out = {
            "gamma": w.gamma(self.stuck.faulty),
            "per_leg": w.per_leg(),
            "faulty": sorted(self.stuck.faulty),
            "contact_map": [_map_row(m) for m in self._map],
            "stance_samples": sum(w.stance),
            "valid_share": w.valid_share(),
        }
        self._map = [[0] * (3 * MAP_BINS) for _ in range(self.n)]
        return out


def _map_row(m: list[int]) -> str:
    """One leg's cycle as a string: '1' contact, '0' none, '?' unknown, ' ' no sample."""
    chars = []
    for b in range(0, len(m), 3):
        samples, contacts, known = m[b], m[b + 1], m[b + 2]
        chars.append(" " if samples == 0 else "?" if known == 0 else "1" if 2 * contacts >= known else "0")
    return "".join(chars)
