"""The one place that builds a backend from a board.

Backends are imported only when chosen, so the simulator and the tests run on a
machine with no serial port, no I2C bus and no MuJoCo.
"""
from __future__ import annotations

BACKENDS = ("kinematic", "physics", "hardware")


def build_hal(board, backend: str = "kinematic", **options):
    """`kinematic` | `physics` (simulators: terrain=, seed=, realtime=, ...) | `hardware`."""
    if backend == "kinematic":
        from polypod.sim.kinematic import KinematicSim
        return KinematicSim(board, **options)
    if backend == "physics":
        from polypod.sim.physics import PhysicsSim
        return PhysicsSim(board, **options)
    if backend == "hardware":
        from polypod.hal.robot import HardwareHal
        return HardwareHal(board, **options)
    raise ValueError(f"unknown backend {backend!r}; choose one of: {', '.join(BACKENDS)}")
