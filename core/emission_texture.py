"""An image that sets the emission of a light's faces (a TV screen showing a picture).

The picture is Cycles' Image Texture node feeding the emission colour: a
linear-RGB image (H, W, 3), already multiplied by the emission strength,
looked up at each face's UV coordinates (an affine map world -> UV per
triangle, as Cycles interpolates UVs linearly over each triangle), with
Cycles' extension (REPEAT, EXTEND, CLIP, MIRROR) and interpolation
(Linear, Closest; Cubic and Smart are read as Linear).

Section 4's cubature path integrates the emission over the visible domain
with a low-degree rule on sub-triangles. A rule point stands for a patch of
the emitter much larger than a texel, so sampling the picture there would
alias; instead each point reads the picture's MEAN over a box the size of
its patch (a prefiltered lookup, exact for the box, from a summed-area
table). The mean of the Closest image (texels as constant cells) over a box
is exact; the Linear image is the Closest image convolved with a one-texel
box, so a box of width sqrt(1 + w^2) (the same variance as the two boxes
convolved) stands for it, which is exact bilinear interpolation when the
patch is a point. Cycles decodes byte sRGB texels AFTER interpolating them
(a bright-dark edge is darker than the linear blend, by a tenth of the
light for a small test card); such an image under Linear interpolation is
tabled as that function sampled 8 x 8 times per texel (fewer for a large
image, where edges are a small part of the picture).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .integrate.cubature import triangle_rule

EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")
INTERPOLATIONS = ("Linear", "Closest", "Cubic", "Smart")
# Images beyond this many texels are box-reduced by an integer factor: the
# finest patch a rule point stands for is never near a texel of such an
# image, and the summed-area table would otherwise take gigabytes.
MAX_TEXELS = 1 << 22
SRGB_SUPERSAMPLING = 8  # samples per texel and axis of a byte sRGB image under Linear interpolation, at most
DETAIL_DEGREE = 5  # the rule the shading uses on textured faces (Dunavant's 7 points)
MAX_DETAIL_LEVELS = 3  # midpoint splits of a textured triangle at most (64 sub-triangles)
MEAN_LEVELS = 6  # midpoint splits at most for a face's mean radiance (4096 sub-triangles)
DETAIL_TOLERANCE = 0.02  # a sub-triangle is "flat" when its rule points' values differ by less (of the face's mean)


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
            raise ValueError(f"emission image interpolation must be one of {INTERPOLATIONS}, got {self.interpolation!r}")
        linear = self.interpolation != "Closest"
        work = img
        if self.srgb:
            k = int(min(SRGB_SUPERSAMPLING, math.isqrt(max(MAX_TEXELS // (img.shape[0] * img.shape[1]), 1))))
            if linear and k > 1:
                # Cycles interpolates the encoded bytes and decodes after
                # (``svm_image_texture``): a dark-bright edge is darker than
                # the linear blend. Sample that function k x k per texel.
                work, linear = _srgb_bilinear(img, k, self.extension), False
            else:
                work = srgb_to_linear(img)
        work = work * float(self.strength)
        r = 1
        while work.shape[0] * work.shape[1] > MAX_TEXELS * r * r:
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

    def radiance(self, face, x, area=None):
        """Radiance (..., 3) at world points x (..., 3) of covered faces
        ``face`` (...); ``area`` (...) the emitter area each point stands
        for (m^2; None: a point sample)."""
        u, v = self.uv(face, x)
        if area is None:
            width = np.zeros(np.shape(u))
        else:
            width = np.sqrt(np.maximum(np.asarray(area) * self.texels_per_area(face), 0.0))
        return self.box_mean(u, v, width)

    # -- per face ---------------------------------------------------------------

    def _rule_values(self, face_rows, tri, degree=DETAIL_DEGREE):
        """Box-filtered values (M, Q, 3) at the rule points of sub-triangles
        tri (M, 3, 3) of faces face_rows (M,), each point standing for 1/Q of
        its sub-triangle."""
        bary, _w = triangle_rule(degree)
        x = np.einsum("qk,mkj->mqj", bary, tri)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        f = np.broadcast_to(face_rows[:, None], x.shape[:2])
        return self.radiance(f, x, np.broadcast_to((area / len(bary))[:, None], x.shape[:2]))

    def face_detail(self, triangles, faces=None):
        """Per triangle (F,) the midpoint splits the cubature needs for the
        picture on it, and its mean radiance (F, 3).

        Splits stop at the first level where, in every sub-triangle, the
        rule points' prefiltered values agree within DETAIL_TOLERANCE of the
        face's mean (the picture is flat at the rule's scale), or where a
        rule point stands for a sixteenth of a texel or less (finer splits
        resolve nothing more), or at MAX_DETAIL_LEVELS. ``triangles`` (F, 3, 3)
        world corners of the faces ``faces`` (F,) (default 0..F-1)."""
        tri = np.asarray(triangles, dtype=np.float64)
        n = len(tri)
        faces = np.arange(n) if faces is None else np.asarray(faces, dtype=np.int64)
        levels = np.zeros(n, dtype=np.int64)
        if n == 0:
            return levels, np.zeros((0, 3))
        q = len(triangle_rule(DETAIL_DEGREE)[1])
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        texels = area * self.texels_per_area(faces)
        # The mean (for power weighting and thresholds, not the shading): the
        # rule on sub-triangles fine enough that a rule point stands for a
        # sixteenth of a texel (boxes reaching over the face's edges then
        # matter little), at most MEAN_LEVELS splits.
        finest = np.clip(np.ceil(np.log(np.maximum(16.0 * texels / q, 1.0)) / np.log(4.0)), 0, MEAN_LEVELS)
        mean = np.zeros((n, 3))
        for lv in np.unique(finest).astype(int):
            sel = np.flatnonzero(finest == lv)
            sub, rows = tri[sel], np.arange(sel.size)
            for _ in range(lv):
                sub, rows = _split4(sub, rows)
            vals = self._rule_values(faces[sel][rows], sub)
            _b, w = triangle_rule(DETAIL_DEGREE)
            np.add.at(mean, sel[rows], np.einsum("mqc,q->mc", vals, w) / 4.0 ** lv)
        scale = np.maximum(mean.max(axis=1), 1e-300)
        active = np.arange(n)
        sub, rows = tri, np.arange(n)
        for lv in range(MAX_DETAIL_LEVELS + 1):
            vals = self._rule_values(faces[active][rows], sub)
            spread = (vals.max(axis=1) - vals.min(axis=1)).max(axis=1) / scale[active][rows]
            rough = np.zeros(active.size, dtype=bool)
            np.logical_or.at(rough, rows, spread > DETAIL_TOLERANCE)
            # A rule point far below a texel sees a constant picture but for
            # texel edges: nothing to gain from splitting further.
            rough &= texels[active] / 4.0 ** lv > q / 16.0
            levels[active] = lv
            if lv == MAX_DETAIL_LEVELS or not np.any(rough):
                break
            keep = rough[rows]
            sub, rows = sub[keep], np.cumsum(rough)[rows[keep]] - 1
            active = active[rough]
            sub, rows = _split4(sub, rows)
        return levels, mean


def _split4(tri, rows):
    """Each triangle (M, 3, 3) into its 4 midpoint children."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    kids = np.stack([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))], axis=1)
    return kids.reshape(-1, 3, 3), np.repeat(rows, 4)


def _texel_index(i, n, extension):
    """Texel indices i (any integers) on an axis of n texels, and whether each
    is inside (CLIP: outside texels read black)."""
    if extension == "REPEAT":
        return i % n, np.ones(i.shape, dtype=bool)
    if extension == "MIRROR":
        m = i % (2 * n)
        return np.where(m >= n, 2 * n - 1 - m, m), np.ones(i.shape, dtype=bool)
    return np.clip(i, 0, n - 1), (i >= 0) & (i < n) if extension == "CLIP" else np.ones(i.shape, dtype=bool)


def _srgb_bilinear(enc, k, extension):
    """(k H, k W, 3) linear values of Cycles' Linear lookup of sRGB texels
    ``enc`` (H, W, 3) at the centres of k x k cells per texel: bilinear in
    the encoded values (texel centres at i + 1/2), then decoded."""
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
    return srgb_to_linear(both)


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

