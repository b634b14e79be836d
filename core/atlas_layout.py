"""Shared lightmap atlases: where each receiver's map goes on SIZE² pages.

Each receiver keeps the UV layout of its mesh in [0, 1]² (linked
duplicates share it) and gets a uniform scale and an offset into a page,
the way game engines store it (Unity's ``lightmapScaleOffset``):
``page_uv = uv * scale + offset``. The rectangle's size follows the
receiver's world surface area and the texel density, so texels have about
the same world size everywhere: its UV layout, which covers ``uv_area`` of
the unit square within the bounding box ``uv_min..uv_max``, is scaled so
that ``density`` texels span a metre.

The packer is a shelf packer over pages (rectangles by decreasing height,
each on the first shelf of the first page with room, else a new shelf or a
new page): simple, deterministic (ties broken by name) and within a few
tens of percent of optimal for the boxes lightmaps give. Plain Python and
numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# Texels of padding around each rectangle: the bake dilates its margin into
# it, and bilinear filtering never reads a neighbour's texels.
RECT_PADDING = 2
# Fraction of a page an automatic density aims to fill: the shelf packer
# wastes the rest in shelf gaps, so the receivers fit on about one page.
AUTO_FILL = 0.55
ATLAS_SIZES = (64, 128, 256, 512, 1024, 2048, 4096, 8192)


class AtlasError(ValueError):
    """Receivers that cannot be laid out, with a one-line message."""


@dataclass(frozen=True)
class Footprint:
    """What the layout needs to know of one receiver."""

    name: str
    world_area: float  # m² of surface
    uv_area: float  # area its triangles cover in its own UV map (of the unit square)
    uv_min: tuple  # (u, v) bounding box of its UVs
    uv_max: tuple
    density: float = 0.0  # texels per metre for this receiver (0: the atlas's)
    resolution: int = 0  # or: the texels its UV square spans (0: from the density)


@dataclass(frozen=True)
class Placement:
    name: str
    page: int
    scale: float  # page_uv = uv * scale + offset (uniform, so texels stay square)
    offset: tuple  # (u, v) on the page, in page units
    rect: tuple  # (x, y, w, h) texels on the page, padding included


def _extent(fp: Footprint):
    w = max(fp.uv_max[0] - fp.uv_min[0], 1e-9)
    h = max(fp.uv_max[1] - fp.uv_min[1], 1e-9)
    return w, h


def texels_per_uv(fp: Footprint, density: float) -> float:
    """Texels the receiver's UV unit spans: its explicit resolution, or the
    density × sqrt(world area / UV area) (a UV unit is that many metres)."""
    if fp.resolution:
        return float(fp.resolution)
    d = fp.density or density
    return d * math.sqrt(fp.world_area / max(fp.uv_area, 1e-12))


def auto_density(footprints, size: int, fill: float = AUTO_FILL) -> float:
    """The texel density at which the receivers without an explicit
    density or resolution, with those that have one, cover ``fill`` of one
    page: the default when the user names an atlas size and no density."""
    fixed, per_d2 = 0.0, 0.0
    for fp in footprints:
        w, h = _extent(fp)
        if fp.resolution or fp.density:
            fixed += texels_per_uv(fp, 0.0) ** 2 * w * h
        else:
            per_d2 += fp.world_area / max(fp.uv_area, 1e-12) * w * h
    room = fill * size * size - fixed
    if per_d2 <= 0:
        return 1.0
    if room <= 0:
        raise AtlasError(f"the receivers with their own density or resolution already fill a {size}² atlas page; "
                         "lower them or choose a larger atlas")
    return math.sqrt(room / per_d2)


def _rect_size(fp: Footprint, density: float):
    t = texels_per_uv(fp, density)
    w, h = _extent(fp)
    return t, math.ceil(t * w) + 2 * RECT_PADDING, math.ceil(t * h) + 2 * RECT_PADDING


def layout(footprints, size: int, density: float = 0.0) -> list:
    """A ``Placement`` for each footprint (in the order given) on as few
    ``size``² pages as the shelf packer needs. ``density`` texels per metre
    (0: ``auto_density``). Raises AtlasError, naming the receiver, when one
    does not fit on a page at its density."""
    if not isinstance(size, int) or size < 16:
        raise AtlasError(f"atlas size must be a whole number of texels, at least 16, got {size!r}")
    footprints = list(footprints)
    names = [fp.name for fp in footprints]
    if len(set(names)) != len(names):
        raise AtlasError("two receivers have the same name")
    for fp in footprints:
        if not (fp.world_area > 0 and fp.uv_area > 0 and math.isfinite(fp.world_area)):
            raise AtlasError(f"receiver {fp.name!r} has no surface or no UV area to place in an atlas")
    if density <= 0:
        # The automatic density: the receivers on one page, shrunk in steps
        # of 10 % where the shelves' gaps push them onto a second.
        density = auto_density(footprints, size)
        for _ in range(20):
            placed = _pack(footprints, size, density)
            if page_count(placed) == 1:
                return placed
            density *= 0.9
    return _pack(footprints, size, density)


def _pack(footprints, size: int, density: float) -> list:
    sized = []
    for fp in footprints:
        t, w, h = _rect_size(fp, density)
        if w > size or h > size:
            why = (f"{fp.resolution} texels" if fp.resolution else f"{fp.density or density:g} texels per metre")
            raise AtlasError(f"receiver {fp.name!r} needs {w} x {h} texels at {why}, more than the {size} x {size} "
                             "atlas page; lower its density or resolution or choose a larger atlas")
        sized.append((fp, t, w, h))
    order = sorted(range(len(sized)), key=lambda i: (-sized[i][3], -sized[i][2], sized[i][0].name))
    pages = []  # per page: list of shelves [y, height, x_used]; and the page's used height
    used_h = []
    placed = {}
    for i in order:
        fp, t, w, h = sized[i]
        spot = None
        for p, shelves in enumerate(pages):
            for shelf in shelves:
                if shelf[1] >= h and shelf[2] + w <= size:
                    spot = (p, shelf[2], shelf[0])
                    shelf[2] += w
                    break
            if spot is None and used_h[p] + h <= size:
                shelves.append([used_h[p], h, w])
                spot = (p, 0, used_h[p])
                used_h[p] += h
            if spot is not None:
                break
        if spot is None:
            pages.append([[0, h, w]])
            used_h.append(h)
            spot = (len(pages) - 1, 0, 0)
        p, x, y = spot
        scale = t / size
        # The UV box's corner lands on the rectangle's inner corner.
        ox = (x + RECT_PADDING) / size - fp.uv_min[0] * scale
        oy = (y + RECT_PADDING) / size - fp.uv_min[1] * scale
        placed[i] = Placement(fp.name, p, scale, (ox, oy), (x, y, w, h))
    return [placed[i] for i in range(len(sized))]


def page_count(placements) -> int:
    return 1 + max((p.page for p in placements), default=-1)
