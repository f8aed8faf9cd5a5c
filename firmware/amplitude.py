"""Amplitude controllers: from the sensed contact ratio of a cycle to the next A_v.

One small interface (`AmplitudeController`) and the paper's two: `open` holds a
fixed A_v, `feedback` is A_v = K_p (gamma_0 - gamma_s). Two more are in
`firmware.adaptive`; `firmware.controllers` maps the board's modes onto them. All
angles in radians.
"""
from __future__ import annotations

from abc import ABC, abstractmethod


class AmplitudeController(ABC):
    """Called at the end of each update window with that window's gamma_s (None when
    no valid sample existed) and the A_v in force; returns the A_v for the next one."""

    name = "base"

    def __init__(self, board):
        c = board.controller
        self.a_min_rad, self.a_max_rad = c.a_v_min_rad, c.a_v_max_rad
        self.start_rad = c.a_v_start_rad

    def clip(self, a_v_rad: float) -> float:
        return min(self.a_max_rad, max(self.a_min_rad, a_v_rad))

    def initial_rad(self) -> float:
        return self.clip(self.start_rad)

    @abstractmethod
    def update(self, gamma: float | None, a_v_rad: float) -> float:
        """The A_v (rad) for the next update window."""


class OpenLoop(AmplitudeController):
    """Fixed A_v (the paper's open-loop controller; A_v = 0 is the plain gait)."""

    name = "open"

    def __init__(self, board, a_v_rad: float | None = None):
        super().__init__(board)
        self.a_v_rad = board.controller.open_a_v_rad if a_v_rad is None else a_v_rad

    def initial_rad(self) -> float:
        return self.a_v_rad

    def update(self, gamma, a_v_rad):
        return self.a_v_rad


class Feedback(AmplitudeController):
    """A_v(T+1) = K_p (gamma_0 - gamma_s(T)), clipped to [A_min, A_max].

    Below zero it clips (a negative amplitude is a phase flip, not less undulation);
    a cycle without a valid sample holds A_v (CONVENTIONS.md, "Controller").
    """

    name = "feedback"

    def __init__(self, board, k_p_rad: float | None = None, gamma_0: float | None = None):
        super().__init__(board)
        self.k_p_rad = board.controller.k_p_rad if k_p_rad is None else k_p_rad
        self.gamma_0 = board.controller.gamma_0 if gamma_0 is None else gamma_0

    def update(self, gamma, a_v_rad):
        if gamma is None:
            return a_v_rad
        return self.clip(self.k_p_rad * (self.gamma_0 - gamma))
