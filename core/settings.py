"""Algorithm settings: the paper's tolerances and the quality presets.

Tolerances are relative to edge length (a segment is parametrised on
t in [0, 1]), as in the paper: RSB epsilon, Voronoi Search nu, MF mu.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .visibility.interface import SEGMENT_EPSILON

# The quality presets, declared once: the panel's enum (ui/properties.py),
# the command line (ui/cli.py) and the API derive their choices from
# this table. "paper" is the paper's algorithm and nothing else (Fig. 7's
# tolerances, no outline refinement, no validation, subdivision or
# fallback); "standard", the default everywhere, adds those repairs and
# locates shadow edges five times as precisely (RSB epsilon 0.01 for the
# paper's 0.05): where an edge lies is most of the error left once the
# repairs are on, and each halving of epsilon costs one test per edge found
# (Fig. 7 floor: RMSE 0.0074 -> 0.0043 for 18.1 -> 20.4 tests per texel;
# the room of bench/room.py: 0.0042 -> 0.0031 for 421 -> 449).
QUALITY_PRESETS = ("draft", "paper", "standard", "high")
DEFAULT_QUALITY = "standard"
PRESET_DESCRIPTIONS = {
    "draft": "Fast preview: coarser tolerances, no outline refinement, visibly rougher penumbrae",
    "paper": "The paper's algorithm exactly (RSB eps 0.05, VS nu 0.25, MF mu 0.333), with no repairs: "
             "for comparisons with the paper",
    "standard": "Five times the paper's edge precision (RSB eps 0.01) plus outline refinement and source "
                "subdivision with validation: the default",
    "high": "Finest tolerances plus adaptive light subdivision: slowest, for final bakes",
}


@dataclass(frozen=True)
class Settings:
    epsilon: float = 0.01  # RSB tolerance (paper Section 2.1; the paper's Fig. 7 used 0.05)
    nu: float = 0.25  # Voronoi Search gap (Section 2.2)
    mu: float = 0.333  # Minimum Finding tolerance (Section 3.3)
    mf_inner_ratio: float = 0.1  # RSB inside MF is ten times finer than mu
    # Beyond the paper: levels of chord refinement of the outline
    # (outline_refinement.py); 0 is the paper's polygon exactly.
    chord_refinement: int = 2
    seed: int = 0
    # Relative trim of both ends of every visibility segment, so a light's
    # own surface and the receiver do not shadow themselves.
    segment_epsilon: float = SEGMENT_EPSILON
    # Source subdivision with validation and the stratified fallback
    # (core/sources/subdivision.py): 0 = the paper's algorithm as is. The field
    # defaults are the "standard" preset's (the default quality).
    max_depth: int = 2
    subdivision_tolerance: float = 0.0
    # Skip lights whose unshadowed contribution is below this fraction of the
    # point's strongest light (0 = never skip).
    light_threshold: float = 0.0

    def __post_init__(self):
        for name in ("epsilon", "nu", "mu", "mf_inner_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 < v < 1.0):
                raise ValueError(f"{name} must be a number in (0, 1), got {v!r}")
        if not (0.0 <= self.segment_epsilon < 0.01):
            raise ValueError(f"segment_epsilon must be in [0, 0.01), got {self.segment_epsilon!r}")
        if not (isinstance(self.chord_refinement, int) and 0 <= self.chord_refinement <= 4):
            raise ValueError(f"chord_refinement must be an integer in [0, 4], got {self.chord_refinement!r}")
        if not isinstance(self.seed, int) or not 0 <= self.seed < 2**64:
            raise ValueError(f"seed must be an integer from 0 to 2**64 - 1, got {self.seed!r}")
        if not (isinstance(self.max_depth, int) and 0 <= self.max_depth <= 8):
            raise ValueError(f"max_depth must be an integer in [0, 8], got {self.max_depth!r}")
        if not (self.subdivision_tolerance >= 0.0 and math.isfinite(self.subdivision_tolerance)):
            raise ValueError(f"subdivision_tolerance must be >= 0, got {self.subdivision_tolerance!r}")
        if not (0.0 <= self.light_threshold < 1.0):
            raise ValueError(f"light_threshold must be in [0, 1), got {self.light_threshold!r}")

    @classmethod
    def preset(cls, quality: str, **overrides) -> "Settings":
        """draft: cheaper than the paper; paper: the paper's algorithm and
        nothing else (Fig. 7's tolerances; exact frustum culling may still
        be passed to shade_light, it changes no answer); standard: the
        repairs on (outline refinement, validation, subdivision to depth 2,
        stratified fallback) and RSB five times as precise as the paper's;
        high: finer tolerances plus adaptive source subdivision."""
        table = {
            "draft": dict(epsilon=0.1, nu=0.34, mu=0.5, chord_refinement=0, max_depth=0),
            "paper": dict(epsilon=0.05, nu=0.25, mu=0.333, chord_refinement=0, max_depth=0,
                          subdivision_tolerance=0.0),
            "standard": dict(epsilon=0.01, nu=0.25, mu=0.333, chord_refinement=2, max_depth=2),
            "high": dict(epsilon=0.005, nu=0.125, mu=0.2, chord_refinement=3, max_depth=3, subdivision_tolerance=0.1),
        }
        if quality not in table:
            raise ValueError(f"unknown quality {quality!r}; choose one of {', '.join(QUALITY_PRESETS)}")
        values = {**table[quality], **overrides}
        if quality == "high" and "subdivision_tolerance" in overrides:
            # One knob for the high preset: as the outline tolerance shrinks,
            # the depth limit and RSB's tolerance follow it, so no other error
            # source puts a floor under the answer (it converges).
            tol = float(overrides["subdivision_tolerance"])
            ratio = max(tol, 1e-6) / table["high"]["subdivision_tolerance"]
            if "max_depth" not in overrides:
                values["max_depth"] = int(np.clip(3 + np.ceil(np.log2(1.0 / ratio)), 3, 6))
            if "epsilon" not in overrides:
                values["epsilon"] = float(np.clip(table["high"]["epsilon"] * np.sqrt(ratio), 0.001, 0.005))
        return cls(**values)

    def with_(self, **changes) -> "Settings":
        return replace(self, **changes)
