"""The controller table: each of the board's controller modes and the class behind it.

`make_controller` builds the board's mode, or a `--controller` spec (`feedback`,
`open`, `open:DEG`, `model`, `seek`). The controllers themselves are in
`firmware.amplitude` (the interface, open, feedback) and `firmware.adaptive`
(model, seek).
"""
from __future__ import annotations

import math

from polypod.firmware.adaptive import ModelController, SeekController
from polypod.firmware.amplitude import AmplitudeController, Feedback, OpenLoop


# The board's controller modes (boards.CONTROLLER_MODES), in its order: a plain table.
CONTROLLERS: dict[str, type[AmplitudeController]] = {
    "open": OpenLoop,
    "feedback": Feedback,
    "model": ModelController,
    "seek": SeekController,
}


def make_controller(board, spec: str | None = None) -> AmplitudeController:
    """`feedback`, `open`, `open:DEG` or any registered mode; default: the board's mode."""
    spec = spec or board.controller.mode
    name, sep, arg = spec.partition(":")
    if name not in CONTROLLERS:
        raise ValueError(f"--controller {spec}: unknown mode; choose one of: "
                         + ", ".join(sorted(CONTROLLERS)) + " (open takes open:DEG)")
    if name == "open" and sep and not arg.strip():
        raise ValueError(f"--controller {spec}: give the amplitude, e.g. open:20 (degrees, "
                         f"0..{math.degrees(board.controller.a_v_max_rad):g}), or plain open for the board's start A_v")
    if name == "open" and arg:
        try:
            deg = float(arg)
        except ValueError:
            raise ValueError(f"--controller {spec}: {arg!r} is not an angle in degrees") from None
        if not 0 <= deg <= math.degrees(board.controller.a_v_max_rad) + 1e-9:
            raise ValueError(f"--controller {spec}: A_v must be within 0..{math.degrees(board.controller.a_v_max_rad):g} deg")
        return OpenLoop(board, math.radians(deg))
    if sep:
        raise ValueError(f"--controller {spec}: mode {name} takes no argument")
    return CONTROLLERS[name](board)
