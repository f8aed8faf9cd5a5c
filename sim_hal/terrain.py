"""Terrain shared by both simulators: the paper's block fields, flat ground, composite
sections and measured height grids.

Rugose terrain (paper, "Rugose terrain construction"): 10 cm x 10 cm blocks whose
heights are independent N(0, 15 R_g / sqrt(2) cm), so that two adjacent blocks differ
by N(0, 15 R_g cm) as in the lab and the mean height does not drift along the path
(a random walk of differences would). Heights come from seeded chunks generated on
demand, so the field is unbounded, deterministic for a seed, and memory stays flat
over any walk. x is forward along the robot's initial heading, 0 at the starting
position of its head; y is to the robot's left.

Spec strings (`--terrain`): `flat`, `rugose:RG`, `composite:RG1@CM1,RG2@CM2,...,RGk`
(section j extends CMj centimetres; the first also covers everything behind the head,
the last is open-ended) and `file:PATH` (a height grid, see `HeightGrid`).
"""
from __future__ import annotations

import csv
import math
from array import array
from dataclasses import dataclass

import numpy as np

BLOCK_M = 0.10          # paper: 10 cm x 10 cm blocks
MAX_HEIGHT_CM = 100.0   # a terrain file's block heights are within +-1 m (the robot stands 10 cm tall)
META_RANGE_CM = {"block_cm": (1.0, 100.0), "origin_x_cm": (-1e5, 1e5), "origin_y_cm": (-1e5, 1e5)}
SIGMA_PER_RG_M = 0.15   # paper: sigma of adjacent differences = 15 R_g cm
CHUNK = 32              # blocks per chunk side
MAX_CHUNKS = 64         # chunks kept (3.2 m x 3.2 m each): a walk regenerates the rest on demand


class TerrainError(ValueError):
    """A bad terrain spec or file; str() is one line with the fix."""


@dataclass(frozen=True)
class Section:
    start_m: float      # x where it begins (-inf for the first)
    rugosity: float


class Terrain:
    """Height of the ground (m) at (x, y); blocks of `block_m`."""

    block_m = BLOCK_M

    def __init__(self, sections: list[Section], seed: int = 0, grid: "HeightGrid | None" = None):
        self.sections = sections
        self.seed = int(seed)
        self.grid = grid
        self.block_m = grid.block_m if grid is not None else BLOCK_M
        self._chunks: dict[tuple[int, int], np.ndarray] = {}
        self._starts = [s.start_m for s in sections]
        self._block_sigma = [s.rugosity * SIGMA_PER_RG_M / math.sqrt(2.0) for s in sections]
        self.is_flat = grid is None and all(s.rugosity == 0 for s in sections)

    def rugosity_at(self, x_m: float) -> float:
        return self.sections[self._section(x_m)].rugosity

    def _section(self, x_m: float) -> int:
        k = 0
        for j, start in enumerate(self._starts):
            if x_m >= start:
                k = j
        return k

    def _normal(self, ix: int, iy: int) -> float:
        cx, cy = ix // CHUNK, iy // CHUNK
        chunk = self._chunks.get((cx, cy))
        if chunk is None:
            if len(self._chunks) >= MAX_CHUNKS:   # a long walk: keep memory flat
                self._chunks.clear()
            rng = np.random.default_rng([self.seed & 0xFFFFFFFF, cx & 0xFFFFFFFF, cy & 0xFFFFFFFF])
            # a flat array of doubles: 8 KiB a chunk, and indexing it is as fast as a list's
            chunk = array("d", rng.standard_normal(CHUNK * CHUNK))
            self._chunks[(cx, cy)] = chunk
        return chunk[(ix - cx * CHUNK) * CHUNK + iy - cy * CHUNK]

    def block_height_m(self, ix: int, iy: int) -> float:
        """Height of block (ix, iy), the block covering [ix b, (ix+1) b) x [iy b, (iy+1) b)."""
        if self.grid is not None:
            return self.grid.block(ix, iy)
        sigma = self._block_sigma[self._section((ix + 0.5) * BLOCK_M)]
        return 0.0 if sigma == 0.0 else sigma * self._normal(ix, iy)

    def height_m(self, x_m: float, y_m: float) -> float:
        if self.is_flat:
            return 0.0
        b = self.block_m
        return self.block_height_m(math.floor(x_m / b), math.floor(y_m / b))

    def heights_m(self, x0_m: float, x1_m: float, y0_m: float, y1_m: float) -> tuple[np.ndarray, float, float]:
        """Block heights covering a rectangle: (array [nx, ny], x of block 0, y of block 0)."""
        b = self.block_m
        ix0, ix1 = math.floor(x0_m / b), math.floor(x1_m / b)
        iy0, iy1 = math.floor(y0_m / b), math.floor(y1_m / b)
        h = np.array([[self.block_height_m(ix, iy) for iy in range(iy0, iy1 + 1)] for ix in range(ix0, ix1 + 1)])
        return h, ix0 * b, iy0 * b


class HeightGrid:
    """A measured terrain: CSV of block heights in centimetres.

    One row per block along x (forward, row 0 first), one column per block across y,
    as the robot sees it from behind: the first column is its leftmost (largest y).
    Optional comment lines before the data set `# block_cm = 10`, `# origin_x_cm =
    -100` (x of row 0's back edge; default: one metre behind the head start) and
    `# origin_y_cm` (y of the first column's left edge; default: the grid centred on
    the path, half a block to the left for an odd number of columns). Origins are
    whole blocks, so the grid's blocks are the simulators' blocks. Outside the grid
    the ground is flat at height 0.
    """

    def __init__(self, path: str):
        self.path = path
        meta, rows = {}, []
        try:
            with open(path, newline="") as f:
                for lineno, line in enumerate(f, 1):
                    s = line.strip()
                    if not s:
                        continue
                    if s.startswith("#"):
                        if "=" in s:
                            k, v = (p.strip() for p in s[1:].split("=", 1))
                            meta[k] = self._number(v, lineno, k, *META_RANGE_CM.get(k, (-math.inf, math.inf)))
                        continue
                    rows.append([self._number(c, lineno, "height", -MAX_HEIGHT_CM, MAX_HEIGHT_CM)
                                 for c in next(csv.reader([s]))])
        except OSError as e:
            raise TerrainError(f"{path}: cannot read terrain file ({e.strerror}); check the path") from None
        if not rows or any(len(r) != len(rows[0]) for r in rows):
            raise TerrainError(f"{path}: a height grid needs rows of equal length (heights in cm, one row per x block)")
        for k in meta:
            if k not in ("block_cm", "origin_x_cm", "origin_y_cm"):
                raise TerrainError(f"{path}: unknown header {k!r}; allowed: block_cm, origin_x_cm, origin_y_cm")
        self.block_m = meta.get("block_cm", 10.0) / 100.0
        self.h = np.array(rows, dtype=float) / 100.0
        b_cm = self.block_m * 100.0
        n_cols = self.h.shape[1]
        self._ix0 = self._whole_blocks(meta.get("origin_x_cm", -100.0), b_cm, "origin_x_cm")
        self._iy_left = self._whole_blocks(meta.get("origin_y_cm", math.ceil(n_cols / 2) * b_cm), b_cm, "origin_y_cm")

    def _whole_blocks(self, cm: float, b_cm: float, key: str) -> int:
        k = round(cm / b_cm)
        if abs(k * b_cm - cm) > 1e-6:
            raise TerrainError(f"{self.path}: {key} = {cm:g} is not a whole number of blocks ({b_cm:g} cm)")
        return k

    def _number(self, text: str, lineno: int, key: str, lo: float, hi: float) -> float:
        try:
            v = float(text)
        except ValueError:
            raise TerrainError(f"{self.path}:{lineno}: {key} {text!r} is not a number (heights in cm)") from None
        if not math.isfinite(v):
            raise TerrainError(f"{self.path}:{lineno}: {key} must be finite")
        if not lo <= v <= hi:
            raise TerrainError(f"{self.path}:{lineno}: {key} {v:g} cm is not physical for this robot; "
                               f"give {lo:g} to {hi:g} cm")
        return v

    def block(self, ix: int, iy: int) -> float:
        r, c = ix - self._ix0, self._iy_left - 1 - iy   # first column = largest y (the left)
        if 0 <= r < self.h.shape[0] and 0 <= c < self.h.shape[1]:
            return float(self.h[r, c])
        return 0.0


def parse_terrain(spec: str) -> tuple[list[Section], str | None]:
    """Spec string -> (sections, grid path or None). Raises TerrainError with the fix."""
    usage = "use flat, rugose:RG, composite:RG1@CM,RG2@CM,...,RGk or file:PATH"
    spec = spec.strip()
    if spec == "flat":
        return [Section(-math.inf, 0.0)], None
    kind, _, rest = spec.partition(":")
    if kind == "file" and rest:
        return [Section(-math.inf, 0.0)], rest
    if kind == "rugose" and rest:
        return [Section(-math.inf, _rugosity(rest, spec, usage))], None
    if kind == "composite" and rest:
        sections, start = [], -math.inf
        parts = rest.split(",")
        for k, part in enumerate(parts):
            rg_text, at, cm_text = part.partition("@")
            rg = _rugosity(rg_text, spec, usage)
            sections.append(Section(start, rg))
            if k < len(parts) - 1:
                if not at:
                    raise TerrainError(f"--terrain {spec}: section {part!r} needs @CM (its length in cm); {usage}")
                try:
                    length_m = float(cm_text) / 100.0
                except ValueError:
                    raise TerrainError(f"--terrain {spec}: {cm_text!r} is not a length in cm; {usage}") from None
                if length_m <= 0:
                    raise TerrainError(f"--terrain {spec}: section lengths must be > 0 cm")
                start = (0.0 if start == -math.inf else start) + length_m
        return sections, None
    raise TerrainError(f"--terrain {spec}: not a terrain; {usage}")


def _rugosity(text: str, spec: str, usage: str) -> float:
    try:
        rg = float(text)
    except ValueError:
        raise TerrainError(f"--terrain {spec}: rugosity {text!r} is not a number; {usage}") from None
    if not 0 <= rg <= 1:
        raise TerrainError(f"--terrain {spec}: rugosity must be from 0 to 1 (the lab used 0, 0.17, 0.32)")
    return rg


def make_terrain(spec: str = "flat", seed: int = 0) -> Terrain:
    sections, grid_path = parse_terrain(spec)
    return Terrain(sections, seed=seed, grid=HeightGrid(grid_path) if grid_path else None)
