"""Procedural terrain (SPEC §2): the five families, solved tiles (§3–§5) and their on-disk cache.

Example::

    from leap.terrain import generate, load_or_solve
    tile = generate("islands", 0)                         # 16 × 10 m at 0.025 m: heights (400, 640)
    solved = load_or_solve("islands", 0, resolution=0.1)  # φ and the chain, cached on disk

Modules: :mod:`.tile` (``Tile``, ``SolvedTile``), :mod:`.primitives` (metric rasterisation
primitives), :mod:`.families` (the generators), :mod:`.cost` (feasibility and cost fields, §3–§4),
:mod:`.chain` (the waypoint chain, §5), :mod:`.solve`, :mod:`.cache`, :mod:`.figures` and
:mod:`.cli` (``leap-terrains``). Figures (matplotlib) are not imported here.
"""

from leap.terrain.cache import load_or_solve, load_or_solve_many
from leap.terrain.families import FAMILY_SPECS, GENERATOR_VERSION, FamilySpec, generate
from leap.terrain.solve import solve_tile, solve_tiles
from leap.terrain.tile import SolvedTile, Tile

__all__ = [
    "FAMILY_SPECS",
    "GENERATOR_VERSION",
    "FamilySpec",
    "SolvedTile",
    "Tile",
    "generate",
    "load_or_solve",
    "load_or_solve_many",
    "solve_tile",
    "solve_tiles",
]
