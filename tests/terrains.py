"""Hand-built terrains for the tests (pytest puts tests/ on the path)."""
import math

from polypod.sim.terrain import Section, Terrain


class Blocks(Terrain):
    """Flat ground with a few blocks (ix, iy) -> height m: a hand-built terrain."""

    def __init__(self, cells: dict):
        super().__init__([Section(-math.inf, 0.0)])
        self.cells = cells
        self.is_flat = False

    def block_height_m(self, ix, iy):
        return self.cells.get((ix, iy), 0.0)
