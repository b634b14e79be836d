"""An image that sets the emission of a light's faces (a TV screen showing a picture).

The picture is Cycles' Image Texture node feeding the emission colour: a
linear-RGB image (H, W, 3), already multiplied by the emission strength,
looked up at each face's UV coordinates (an affine map world -> UV per
triangle, as Cycles interpolates UVs linearly over each triangle), with
Cycles' extension (REPEAT, EXTEND, CLIP, MIRROR) and interpolation
(Linear, Closest; Cubic and Smart are read as Linear). Under CLIP, Cycles
blends the edge texels with black for half a texel outside the image;
here the image stops at its edge.

Section 4's cubature path integrates the emission over the visible domain
with a low-degree rule on sub-triangles. A rule point stands for a patch
that may hold many texels, so sampling the picture there would alias. The
picture is tabled as constant cells: Closest's texels as they are; under
Linear, Cycles' bilinear lookup sampled 8 x 8 times per texel (fewer for a
large image), which also follows Cycles in decoding byte sRGB texels AFTER
interpolating them (``svm_image_texture``: a bright-dark edge is darker
than the linear blend, a tenth of the light of a small test card). Then:

- the exact mean of the cells over any triangle, by Green's theorem (the
  area integral is the contour integral of F dy, F each row's running
  integral), row by row, on a box-reduced level of the picture when the
  triangle spans more than ROW_CAP rows (``triangle_means``);
- box means from a summed-area table (``box_mean``), each rule point reading
  its share of the sub-triangle, scaled so the rule's mean over the
  sub-triangle is the exact one (``radiance``);
- per face, the midpoint splits the picture's detail asks for
  (``face_detail``) and its exact mean (the light's ``radiance``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")
INTERPOLATIONS = ("Linear", "Closest", "Cubic", "Smart")
# Pictures beyond this many cells are box-reduced by a power of two: the
# finest patch a rule point stands for is never near a texel of such an
# image, and the tables would otherwise take gigabytes.
MAX_TEXELS = 1 << 22
LINEAR_SUPERSAMPLING = 8  # cells per texel and axis of an image under Linear interpolation, at most
ROW_CAP = 32  # cell rows a triangle's exact mean walks at most (coarser pyramid levels beyond)
MAX_DETAIL_LEVELS = 3  # midpoint splits of a textured triangle at most (64 sub-triangles)
# A sub-triangle is "flat" when its children's means differ from its own by
# less than this fraction of the face's mean.
DETAIL_TOLERANCE = 0.02


def _box_reduce(img: np.ndarray, k: int) -> np.ndarray:
    """Mean of k x k blocks (edges: the partial blocks' own means)."""
    h, w = img.shape[:2]
    hh, ww = -(-h // k), -(-w // k)
    pad = np.pad(img, ((0, hh * k - h), (0, ww * k - w), (0, 0)))
    cnt = np.pad(np.ones((h, w)), ((0, hh * k - h), (0, ww * k - w)))
    s = pad.reshape(hh, k, ww, k, -1).sum(axis=(1, 3))
    return s / cnt.reshape(hh, k, ww, k).sum(axis=(1, 3))[..., None]


@dataclass(frozen=True)
class EmissionTexture:
    """``image`` (H, W, 3) texel values, row 0 at v = 0 (Blender's pixel
    order): linear radiance, or with ``srgb`` the sRGB-encoded texels of a
    byte image in [0, 1], decoded as Cycles decodes them and then multiplied
    by ``strength``; ``uv_maps`` (F, 2, 4) per face the affine map world
    (x, y, z, 1) -> (u, v), NaN for faces the image does not cover (they
    keep their uniform radiance); ``extension`` and ``interpolation`` as
    Cycles names them."""

    image: np.ndarray
    uv_maps: np.ndarray
    extension: str = "REPEAT"
    interpolation: str = "Linear"
    srgb: bool = False
    strength: float = 1.0
    sat: np.ndarray = field(init=False, repr=False)  # summed-area table (rows+1, columns+1, 3) of the looked-up image
    dims: tuple = field(init=False, repr=False)  # (W', H'): texels of the looked-up image across the UV square
    period: tuple = field(init=False, repr=False)  # (columns, rows) of the table (2W', 2H' mirrored)
    box_linear: bool = field(init=False, repr=False)  # the lookup adds Linear interpolation's one-texel box
    rows: list = field(init=False, repr=False)  # ``_RowTables`` of the picture as cells, and of its box reductions

    def __post_init__(self):
        img = np.asarray(self.image, dtype=np.float64)
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[0] < 1 or img.shape[1] < 1:
            raise ValueError(f"emission image must be an (H, W, 3) array, got shape {img.shape}")
        if not np.all(np.isfinite(img)) or np.any(img < 0):
            raise ValueError("emission image must be finite and non-negative")
        if not (isinstance(self.strength, (int, float)) and math.isfinite(self.strength) and self.strength >= 0):
            raise ValueError(f"emission image strength must be a finite number >= 0, got {self.strength!r}")
        uv = np.asarray(self.uv_maps, dtype=np.float64)
        if uv.ndim != 3 or uv.shape[1:] != (2, 4):
            raise ValueError(f"emission uv_maps must be an (F, 2, 4) array, got shape {uv.shape}")
        if np.any(np.isinf(uv)) or np.any(np.isnan(uv).any(axis=(1, 2)) & ~np.isnan(uv).all(axis=(1, 2))):
            raise ValueError("emission uv_maps must be finite (or all NaN for a face the image does not cover)")
        if self.extension not in EXTENSIONS:
            raise ValueError(f"emission image extension must be one of {EXTENSIONS}, got {self.extension!r}")
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"emission image interpolation must be one of {INTERPOLATIONS}, "
                             f"got {self.interpolation!r}")
        linear = self.interpolation != "Closest"
        work = img
        # MIRROR tables hold the picture 2 x 2 times: a quarter of the budget each.
        budget = MAX_TEXELS // 4 if self.extension == "MIRROR" else MAX_TEXELS
        k = int(min(LINEAR_SUPERSAMPLING, math.isqrt(max(budget // (img.shape[0] * img.shape[1]), 1))))
        if linear and k > 1:
            # Cells of k x k samples per texel of Cycles' bilinear lookup
            # (for sRGB bytes: interpolated encoded, then decoded, as
            # ``svm_image_texture`` does, darker across an edge than a
            # linear blend), so the picture is constant cells either way.
            work, linear = _bilinear_cells(img, k, self.extension, self.srgb), False
        elif self.srgb:
            work = srgb_to_linear(img)
        work = work * float(self.strength)
        r = 1
        while work.shape[0] * work.shape[1] > budget * r * r:
            r *= 2
        if r > 1:
            work = _box_reduce(work, r)
        dims = (work.shape[1], work.shape[0])
        if self.extension == "MIRROR":
            # Mirroring is repeating the image mirrored into a 2 x 2 tile.
            top = np.concatenate([work, work[:, ::-1]], axis=1)
            work = np.concatenate([top, top[::-1]], axis=0)
        h, w = work.shape[:2]
        sat = np.zeros((h + 1, w + 1, 3))
        sat[1:, 1:] = work.cumsum(axis=0).cumsum(axis=1)
        object.__setattr__(self, "rows", _pyramid(work, self.extension, dims))
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "uv_maps", uv)
        object.__setattr__(self, "sat", sat)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "period", (w, h))
        object.__setattr__(self, "box_linear", linear)

    @property
    def covered(self) -> np.ndarray:
        """(F,) True for faces the image covers."""
        return ~np.isnan(self.uv_maps[:, 0, 0])

    @property
    def texel_size(self) -> tuple:
        """(W', H') of the image as looked up (after any supersampling or box reduction)."""
        return self.dims

    # -- the summed-area table ----------------------------------------------

    def _sat_inside(self, x, y):
        """The table at x in [0, W'], y in [0, H'] (texel units), bilinear in
        each cell, which is exact for constant texels."""
        w, h = self.period
        i = np.clip(np.floor(x), 0, w - 1).astype(np.int64)
        j = np.clip(np.floor(y), 0, h - 1).astype(np.int64)
        tx, ty = (x - i)[..., None], (y - j)[..., None]
        s = self.sat
        return ((1 - ty) * ((1 - tx) * s[j, i] + tx * s[j, i + 1])
                + ty * ((1 - tx) * s[j + 1, i] + tx * s[j + 1, i + 1]))

    def _sat_at(self, x, y):
        """Integral of the extended image over [0, x] x [0, y] (signed), (..., 3)."""
        w, h = self.period
        if self.extension in ("REPEAT", "MIRROR"):
            qx, qy = np.floor(x / w), np.floor(y / h)
            rx, ry = x - qx * w, y - qy * h
            full = self.sat[h, w]
            return ((qx * qy)[..., None] * full + qx[..., None] * self._sat_inside(np.full_like(x, w), ry)
                    + qy[..., None] * self._sat_inside(rx, np.full_like(y, h)) + self._sat_inside(rx, ry))
        cx, cy = np.clip(x, 0, w), np.clip(y, 0, h)
        inside = self._sat_inside(cx, cy)
        if self.extension == "CLIP":
            return inside
        # EXTEND: the edge texels continue outward.
        ex, ey = (x - cx)[..., None], (y - cy)[..., None]
        ei = np.where(x < 0, 0, w - 1)
        ej = np.where(y < 0, 0, h - 1)
        col = self._sat_inside(ei + 1.0, cy) - self._sat_inside(ei.astype(np.float64), cy)
        row = self._sat_inside(cx, ej + 1.0) - self._sat_inside(cx, ej.astype(np.float64))
        s = self.sat
        corner = (s[ej + 1, ei + 1] - s[ej, ei + 1] - s[ej + 1, ei] + s[ej, ei])
        return inside + ex * col + ey * row + ex * ey * corner

    def _nearest(self, x, y):
        """The texel under (x, y) (texel units), with the extension."""
        w, h = self.period
        i, j = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        if self.extension in ("REPEAT", "MIRROR"):
            i, j = i % w, j % h
        out = np.clip(i, 0, w - 1), np.clip(j, 0, h - 1)
        s = self.sat
        ii, jj = out
        val = s[jj + 1, ii + 1] - s[jj, ii + 1] - s[jj + 1, ii] + s[jj, ii]
        if self.extension == "CLIP":
            val = np.where(((i >= 0) & (i < w) & (j >= 0) & (j < h))[..., None], val, 0.0)
        return val

    # -- lookups --------------------------------------------------------------

    def box_mean(self, u, v, width):
        """Mean (..., 3) of the picture over square boxes centred at UV (u, v)
        (...), ``width`` (...) texels wide (0: a point sample)."""
        w, h = self.texel_size
        x, y = np.asarray(u, dtype=np.float64) * w, np.asarray(v, dtype=np.float64) * h
        width = np.broadcast_to(np.asarray(width, dtype=np.float64), x.shape)
        linear = self.box_linear
        if linear:
            width = np.sqrt(1.0 + width * width)
        half = 0.5 * np.maximum(width, 1e-9)
        s = (self._sat_at(x + half, y + half) - self._sat_at(x - half, y + half)
             - self._sat_at(x + half, y - half) + self._sat_at(x - half, y - half))
        mean = s / (4.0 * half * half)[..., None]
        if not linear:
            # Below half a texel the box sits (mostly) in one texel: its
            # value is exact and spares the table's cancellation.
            mean = np.where((width < 0.5)[..., None], self._nearest(x, y), mean)
        return np.maximum(mean, 0.0)

    def uv(self, face, x):
        """(u, v) of world points x (..., 3) on faces ``face`` (...)."""
        m = self.uv_maps[np.asarray(face)]
        uv = np.einsum("...kj,...j->...k", m[..., :3], np.asarray(x)) + m[..., 3]
        return uv[..., 0], uv[..., 1]

    def texels_per_area(self, face) -> np.ndarray:
        """Texels per square metre of emitter on faces ``face`` (...):
        |det| of the UV map on the face's plane times W' x H'."""
        m = self.uv_maps[np.asarray(face)][..., :3]
        # The map's two rows are tangent to the face (zero along its normal),
        # so |a x b| is the face's UV area per world area.
        w, h = self.texel_size
        return np.linalg.norm(np.cross(m[..., 0, :], m[..., 1, :]), axis=-1) * w * h

    def radiance(self, face, x, patches=None, weights=None):
        """Radiance (R, Q, 3) at world points x (R, Q, 3) of covered faces
        ``face`` (R, Q). With ``patches`` (R, 3, 3), the sub-triangle each
        row's points lie in, and the rule's ``weights`` (Q,): each point
        reads the picture's box mean over its share of the sub-triangle
        (prefiltered at the rule's scale), scaled so that the rule's mean
        over the sub-triangle is the picture's EXACT mean there
        (``triangle_means``): the zeroth moment exact, the rule's points
        carrying only how the picture varies across the sub-triangle (a
        grid of texel edges lined up with the sub-triangles cannot bias
        it). None: point samples."""
        if patches is None:
            u, v = self.uv(face, x)
            return self.box_mean(u, v, np.zeros(np.shape(u)))
        face = np.asarray(face)
        tri = np.asarray(patches, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64)
        # Points that see a face whole share its sub-triangles (and so the
        # rule's points): read each distinct sub-triangle once.
        key = np.concatenate([face[:, :1].astype(np.float64), tri.reshape(-1, 9)], axis=1)
        _key, first, back = np.unique(key, axis=0, return_index=True, return_inverse=True)
        if len(first) < len(tri):
            return self.radiance(face[first], np.asarray(x)[first], tri[first], w)[back.reshape(-1)]
        u, v = self.uv(face, x)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        width = np.sqrt(area * self.texels_per_area(face[:, 0]) / len(w))
        samples = self.box_mean(u, v, np.broadcast_to(width[:, None], np.shape(u)))
        means = self.triangle_means(face[:, 0], tri)
        rule = np.einsum("rqc,q->rc", samples, w)
        # Scaled, not shifted: a shift would go negative beside a dark
        # texel and clipping it would bias the light upwards.
        ok = rule > 1e-12 * np.maximum(means, 1e-300)
        scale = np.where(ok, means / np.where(ok, rule, 1.0), 0.0)
        return np.where(ok[:, None, :], samples * scale[:, None, :], means[:, None, :])

    def triangle_means(self, face, triangles) -> np.ndarray:
        """Exact mean radiance (R, 3) of the picture (as constant cells) over
        world triangles (R, 3, 3) on covered faces ``face`` (R,), by Green's
        theorem: the area integral is the contour integral of F dy, F the
        row-wise integral, summed row by row. The cost is per row, so a
        triangle spanning more than ROW_CAP rows is integrated over the
        picture box-reduced until it spans no more (exact for the reduced
        picture; neighbouring sub-triangles' errors along a shared edge
        cancel in their sum). Zero-area ones: the value at the centroid."""
        face = np.asarray(face, dtype=np.int64)
        tri = np.asarray(triangles, dtype=np.float64)
        if len(tri) == 0:
            return np.zeros((0, 3))
        # The same sub-triangles recur for every point that sees a whole
        # face: integrate each distinct one once.
        key = np.concatenate([face[:, None].astype(np.float64), tri.reshape(-1, 9)], axis=1)
        key, first, back = np.unique(key, axis=0, return_index=True, return_inverse=True)
        if len(key) < len(tri):
            return self.triangle_means(face[first], tri[first])[back.reshape(-1)]
        out = np.zeros((len(tri), 3))
        m = self.uv_maps[face]
        uvc = np.einsum("rkj,rcj->rck", m[..., :3], tri) + m[:, None, :, 3]
        w, h = self.texel_size
        xs, ys = uvc[..., 0] * w, uvc[..., 1] * h  # (R, 3) cell units
        area2 = (xs[:, 1] - xs[:, 0]) * (ys[:, 2] - ys[:, 0]) - (xs[:, 2] - xs[:, 0]) * (ys[:, 1] - ys[:, 0])
        span = np.ceil(ys.max(axis=1)) - np.floor(ys.min(axis=1))
        # The pyramid level whose cells keep the row loop within ROW_CAP rows.
        level = np.clip(np.ceil(np.log2(np.maximum(span, 1.0) / ROW_CAP)), 0, len(self.rows) - 1).astype(np.int64)
        flat = np.abs(area2) <= 1e-12
        for p in np.unique(level[~flat]):
            e = np.flatnonzero((level == p) & ~flat)
            tables, k = self.rows[p], 0.5 ** p
            if tables.cells.shape[:2] == (1, 1):  # a periodic picture reduced to its mean
                out[e] = tables.cells[0, 0]
                continue
            acc = np.zeros((e.size, 3))
            for a, b in ((0, 1), (1, 2), (2, 0)):
                acc += tables.edge_integrals(xs[e, a] * k, ys[e, a] * k, xs[e, b] * k, ys[e, b] * k)
            out[e] = acc / (0.5 * area2[e] * k * k)[:, None]
        o = np.flatnonzero(flat)
        if o.size:
            c = uvc[o].mean(axis=1)
            out[o] = self.box_mean(c[:, 0], c[:, 1], np.zeros(o.size))
        return np.maximum(out, 0.0)

    # -- per face ---------------------------------------------------------------

    def face_detail(self, triangles, faces=None):
        """Per triangle (F,) the midpoint splits the cubature needs for the
        picture on it, and its exact mean radiance (F, 3).

        A level is enough when each of its sub-triangles' four children has
        (within DETAIL_TOLERANCE of the face's mean) the sub-triangle's own
        mean: the picture is flat at that scale, so a sub-triangle's mean
        times the rule's geometry weights is its integral. Splits stop too
        where sub-triangles hold a quarter cell or less, and at
        MAX_DETAIL_LEVELS. ``triangles`` (F, 3, 3) world corners of faces
        ``faces`` (F,) (default 0..F-1)."""
        tri = np.asarray(triangles, dtype=np.float64)
        n = len(tri)
        faces = np.arange(n) if faces is None else np.asarray(faces, dtype=np.int64)
        levels = np.zeros(n, dtype=np.int64)
        if n == 0:
            return levels, np.zeros((0, 3))
        mean = self.triangle_means(faces, tri)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        cells = area * self.texels_per_area(faces)
        scale = np.maximum(mean.max(axis=1), 1e-300)
        active = np.arange(n)
        sub, rows, sub_mean = tri, np.arange(n), mean
        for lv in range(MAX_DETAIL_LEVELS + 1):
            levels[active] = lv
            if lv == MAX_DETAIL_LEVELS:
                break
            kids, kid_rows = _split4(sub, rows)
            kid_mean = self.triangle_means(faces[active][kid_rows], kids)
            diff = np.abs(kid_mean - np.repeat(sub_mean, 4, axis=0)).max(axis=1) / scale[active][kid_rows]
            rough = np.zeros(active.size, dtype=bool)
            np.logical_or.at(rough, kid_rows, diff > DETAIL_TOLERANCE)
            rough &= cells[active] / 4.0 ** lv > 0.25
            if not np.any(rough):
                break
            keep = rough[kid_rows]
            sub, sub_mean = kids[keep], kid_mean[keep]
            rows = (np.cumsum(rough) - 1)[kid_rows[keep]]
            active = active[rough]
        return levels, mean


def _split4(tri, rows):
    """Each triangle (M, 3, 3) into its 4 midpoint children."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    kids = np.stack([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=1)
    return kids.reshape(-1, 3, 3), np.repeat(rows, 4)


class _RowTables:
    """One picture as constant cells (rows, columns, 3) with, per row, F (the
    integral along it from 0) and G (the integral of F) at cell boundaries:
    the exact integral over a triangle by Green's theorem, row by row."""

    def __init__(self, cells, extension):
        self.cells, self.extension = cells, extension
        h, w = cells.shape[:2]
        self.row_f = np.zeros((h, w + 1, 3))
        self.row_f[:, 1:] = cells.cumsum(axis=1)
        self.row_g = np.zeros((h, w + 1, 3))
        self.row_g[:, 1:] = np.cumsum(self.row_f[:, :-1] + 0.5 * cells, axis=1)

    def row_fg(self, j, x):
        """F and G (..., 3) of cell rows j (..., any integers) at x (...)
        (cell units), with the extension: F(x) the row's integral over
        [0, x], G(x) the integral of F over [0, x]."""
        w, h = self.cells.shape[1], self.cells.shape[0]
        ext = self.extension
        if ext in ("REPEAT", "MIRROR"):
            jj, row_in = j % h, None
        else:
            jj = np.clip(j, 0, h - 1)
            row_in = (j >= 0) & (j < h) if ext == "CLIP" else None
        full_f, full_g = self.row_f[jj, w], self.row_g[jj, w]

        def inside(r):
            i = np.clip(np.floor(r), 0, w - 1).astype(np.int64)
            t = (r - i)[..., None]
            f = self.cells[jj, i]
            return self.row_f[jj, i] + t * f, self.row_g[jj, i] + t * self.row_f[jj, i] + 0.5 * t * t * f

        if ext in ("REPEAT", "MIRROR"):
            q = np.floor(x / w)
            r = x - q * w
            fr, gr = inside(r)
            q_ = q[..., None]
            return (q_ * full_f + fr,
                    full_f * w * (q_ * (q_ - 1.0) * 0.5) + q_ * full_g + q_ * full_f * r[..., None] + gr)
        c = np.clip(x, 0, w)
        fr, gr = inside(c)
        below, above = np.minimum(x, 0.0)[..., None], np.maximum(x - w, 0.0)[..., None]
        if ext == "CLIP":
            f_out, g_out = fr, gr + full_f * above
        else:  # EXTEND: the first and last cells continue outward
            first, last = self.cells[jj, 0], self.cells[jj, w - 1]
            f_out = fr + below * first + above * last
            g_out = gr + 0.5 * below * below * first + full_f * above + 0.5 * above * above * last
        if row_in is not None:
            f_out, g_out = f_out * row_in[..., None], g_out * row_in[..., None]
        return f_out, g_out

    def edge_integrals(self, xa, ya, xb, yb):
        """Line integrals (E, 3) of F dy along edges (xa, ya) -> (xb, yb)
        (cell units), row by row (F is linear in x within a row, so each
        row's piece is a difference of G)."""
        lo, hi = np.minimum(ya, yb), np.maximum(ya, yb)
        sgn = np.sign(yb - ya)[:, None]
        j0 = np.floor(lo).astype(np.int64)
        rows = np.maximum(np.ceil(hi).astype(np.int64) - j0, 0)
        dy = yb - ya
        slope = np.where(dy != 0.0, (xb - xa) / np.where(dy != 0.0, dy, 1.0), 0.0)
        total = np.zeros((len(xa), 3))
        for k in range(int(rows.max(initial=0))):
            j = j0 + k
            y1, y2 = np.maximum(lo, j), np.minimum(hi, j + 1.0)
            live = (k < rows) & (y2 > y1)
            x1, x2 = xa + (y1 - ya) * slope, xa + (y2 - ya) * slope
            f1, g1 = self.row_fg(j, x1)
            f2, g2 = self.row_fg(j, x2)
            fm, _ = self.row_fg(j, 0.5 * (x1 + x2))
            steep = np.abs(x2 - x1) > 1e-9 * np.maximum(np.abs(x1), 1.0)
            seg = np.where(steep[:, None], (g2 - g1) / np.where(steep, slope, 1.0)[:, None],
                           fm * (y2 - y1)[:, None])
            total += np.where(live[:, None], seg, 0.0)
        return sgn * total



def _pyramid(cells, extension, dims):
    """Row tables of the picture and of its 2 x 2 box reductions: level p
    holds cells 2^p wide. Periodic extensions need sizes that halve
    exactly (else the period would drift); EXTEND and CLIP pad the far
    edges with what the extension shows there (edge cells, black). A
    periodic picture is reduced on below ROW_CAP rows, down to one cell
    where its sizes allow: a triangle spanning many periods (a tiled UV
    map) then walks at most ROW_CAP rows of a coarser level, or none (one
    cell: the picture's mean), instead of every row of every period."""
    levels = [_RowTables(cells, extension)]
    w, h = dims
    work = cells
    periodic = extension in ("REPEAT", "MIRROR")
    while work.shape[0] > ROW_CAP or (periodic and work.shape[0] > 1 and work.shape[1] > 1):
        if periodic:
            if work.shape[0] % 2 or work.shape[1] % 2:
                break
            pad = work
        else:
            ph, pw = work.shape[0] % 2, work.shape[1] % 2
            pad = np.pad(work, ((0, ph), (0, pw), (0, 0)), mode="edge" if extension == "EXTEND" else "constant")
        work = 0.25 * (pad[0::2, 0::2] + pad[1::2, 0::2] + pad[0::2, 1::2] + pad[1::2, 1::2])
        levels.append(_RowTables(work, extension))
    return levels


def _texel_index(i, n, extension):
    """Texel indices i (any integers) on an axis of n texels, and whether each
    is inside (CLIP: outside texels read black)."""
    if extension == "REPEAT":
        return i % n, np.ones(i.shape, dtype=bool)
    if extension == "MIRROR":
        m = i % (2 * n)
        return np.where(m >= n, 2 * n - 1 - m, m), np.ones(i.shape, dtype=bool)
    return np.clip(i, 0, n - 1), (i >= 0) & (i < n) if extension == "CLIP" else np.ones(i.shape, dtype=bool)


def _bilinear_cells(enc, k, extension, srgb):
    """(k H, k W, 3) linear values of Cycles' Linear lookup of texels ``enc``
    (H, W, 3) at the centres of k x k cells per texel: bilinear (texel
    centres at i + 1/2), then decoded if ``srgb``."""
    h, w = enc.shape[:2]

    def axis(n):
        c = (np.arange(n * k) + 0.5) / k - 0.5
        i0 = np.floor(c).astype(np.int64)
        t = c - i0
        a, in_a = _texel_index(i0, n, extension)
        b, in_b = _texel_index(i0 + 1, n, extension)
        return a, b, (1 - t) * in_a, t * in_b

    xa, xb, xwa, xwb = axis(w)
    ya, yb, ywa, ywb = axis(h)
    rows = enc[:, xa] * xwa[None, :, None] + enc[:, xb] * xwb[None, :, None]  # (H, kW, 3)
    both = rows[ya] * ywa[:, None, None] + rows[yb] * ywb[:, None, None]  # (kH, kW, 3)
    return srgb_to_linear(both) if srgb else both


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1), as Cycles applies
    it to byte sRGB texels (``color_srgb_to_linear``)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((np.maximum(c, 0.04045) + 0.055) / 1.055) ** 2.4)


def affine_uv_maps(corners, uvs) -> np.ndarray:
    """(T, 2, 4) affine maps world -> UV of triangles with world corners
    (T, 3, 3) and corner UVs (T, 3, 2), tangent to each triangle (no
    change along its normal); NaN for a zero-area triangle."""
    p = np.asarray(corners, dtype=np.float64)
    t = np.asarray(uvs, dtype=np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    n = np.cross(e1, e2)
    m = np.stack([e1, e2, n], axis=2)  # columns
    det = np.linalg.det(m) if len(m) else np.zeros(0)
    ok = np.isfinite(det) & (np.abs(det) > 0.0)
    m = np.where(ok[:, None, None], m, np.eye(3))
    d = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 0], np.zeros_like(t[:, 0])], axis=2)  # (T, 2, 3)
    a = np.where(ok[:, None, None], d @ np.linalg.inv(m), np.nan)
    b = t[:, 0] - np.einsum("tkj,tj->tk", a, p[:, 0])
    return np.concatenate([a, b[:, :, None]], axis=2)

