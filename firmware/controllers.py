"""Amplitude controllers: from the sensed contact ratio of a cycle to the next A_v.

One small interface (`AmplitudeController`) so modes plug in: `open` holds a fixed
A_v, `feedback` is the paper's A_v = K_p (gamma_0 - gamma_s). Further modes register
in `CONTROLLERS`. All angles in radians.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Callable


class AmplitudeController(ABC):
    """Called at the end of each update window with that window's gamma_s (None when
    no valid sample existed) and the A_v in force; returns the A_v for the next one."""

    name = "base"

    def __init__(self, board):
        c = board.controller
        self.a_min, self.a_max = c.a_v_min_rad, c.a_v_max_rad
        self.start_rad = c.a_v_start_rad

    def clip(self, a_v_rad: float) -> float:
        return min(self.a_max, max(self.a_min, a_v_rad))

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
        self.a_v = board.controller.open_a_v_rad if a_v_rad is None else a_v_rad

    def initial_rad(self) -> float:
        return self.a_v

    def update(self, gamma, a_v_rad):
        return self.a_v


class Feedback(AmplitudeController):
    """A_v(T+1) = K_p (gamma_0 - gamma_s(T)), clipped to [A_min, A_max].

    Below zero it clips (a negative amplitude is a phase flip, not less undulation);
    a cycle without a valid sample holds A_v (NOTES.md, "Controller").
    """

    name = "feedback"

    def __init__(self, board, k_p_rad: float | None = None, gamma_0: float | None = None):
        super().__init__(board)
        self.k_p = board.controller.k_p_rad if k_p_rad is None else k_p_rad
        self.gamma_0 = board.controller.gamma_0 if gamma_0 is None else gamma_0

    def update(self, gamma, a_v_rad):
        if gamma is None:
            return a_v_rad
        return self.clip(self.k_p * (self.gamma_0 - gamma))


CONTROLLERS: dict[str, Callable] = {"open": OpenLoop, "feedback": Feedback}


def make_controller(board, spec: str | None = None) -> AmplitudeController:
    """`feedback`, `open`, `open:DEG` or any registered mode; default: the board's mode."""
    spec = spec or board.controller.mode
    name, _, arg = spec.partition(":")
    from polypod.firmware import adaptive  # noqa: F401  (registers model and seek; imported here: it imports this module)
    if name not in CONTROLLERS:
        raise ValueError(f"--controller {spec}: unknown mode; choose one of: "
                         + ", ".join(sorted(CONTROLLERS)) + " (open takes open:DEG)")
    if name == "open" and arg:
        try:
            deg = float(arg)
        except ValueError:
            raise ValueError(f"--controller {spec}: {arg!r} is not an angle in degrees") from None
        if not 0 <= deg <= math.degrees(board.controller.a_v_max_rad) + 1e-9:
            raise ValueError(f"--controller {spec}: A_v must be within 0..{math.degrees(board.controller.a_v_max_rad):g} deg")
        return OpenLoop(board, math.radians(deg))
    if arg:
        raise ValueError(f"--controller {spec}: mode {name} takes no argument")
    return CONTROLLERS[name](board)
