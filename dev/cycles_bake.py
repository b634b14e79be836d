"""Where Cycles' bake samples a texel: the part of it whose average a bake is.

Cycles jitters each bake sample uniformly over a square about the texel
centre (and draws again when the point leaves the centre's triangle), so a
bake value is that square's mean, not the texel centre's value: the central
half (0.5 x 0.5 texels) up to Blender 5.1, the whole texel from 5.2 on.
Measured with an EMIT bake of a hard step 0.4 texels right of a texel centre
at 1024 samples: 0.000 on 4.2 to 5.1 (the half-texel square does not reach
the step), 0.102 on 5.2 and 5.3 (a tenth of the whole texel lies past it).
Comparisons with Cycles average Penumbra over the same square.
"""
from __future__ import annotations

import numpy as np


def footprint_width(version) -> float:
    """The side of the square Cycles' bake averages, in texels, for a Blender
    ``version`` tuple (``bpy.app.version``)."""
    return 1.0 if tuple(version) >= (5, 2, 0) else 0.5


def footprint_offsets(n: int, version) -> np.ndarray:
    """(n,) positions across a texel (0 = its left edge, 1 = its right edge):
    the centres of n equal cells of the footprint, for an n x n average."""
    w = footprint_width(version)
    return 0.5 - 0.5 * w + (np.arange(n) + 0.5) / n * w
