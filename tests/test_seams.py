"""Seam finding and blending (core/points/seams.py) against cases whose
answer is known by construction."""
import numpy as np
import pytest

from penumbra.core.points import seams


def _two_islands():
    """A unit square in 3D as two triangles sharing the diagonal, split in
    UV: triangle A on the left half of the map, triangle B on the right."""
    p = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0]],
                  [[0, 0, 0], [1, 1, 0], [0, 1, 0]]], dtype=float)
    uv = np.array([[[0.05, 0.05], [0.45, 0.05], [0.45, 0.45]],
                   [[0.55, 0.05], [0.95, 0.45], [0.55, 0.45]]], dtype=float)
    return p, uv


def test_the_shared_split_edge_is_the_one_seam():
    p, uv = _two_islands()
    uva, uvb = seams.find_seams(p, uv)
    assert len(uva) == 1
    ends_a = {tuple(np.round(e, 6)) for e in uva[0]}
    ends_b = {tuple(np.round(e, 6)) for e in uvb[0]}
    assert ends_a == {(0.05, 0.05), (0.45, 0.45)}
    assert ends_b == {(0.55, 0.05), (0.95, 0.45)}


def test_a_cube_with_one_island_per_face_has_twelve_seams_and_creases_can_be_kept():
    # 6 faces x 2 triangles, each face its own UV square: every one of the 12 cube edges is a seam.
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    pos, uv, nrm = [], [], []
    for k, (a, b, c, d) in enumerate(faces):
        ox = (k % 3) / 3.0
        oy = (k // 3) / 2.0
        sq = np.array([[ox, oy], [ox + 0.3, oy], [ox + 0.3, oy + 0.4], [ox, oy + 0.4]])
        q = corners[[a, b, c, d]]
        n = np.cross(q[1] - q[0], q[2] - q[0])
        n /= np.linalg.norm(n)
        for tri in ((0, 1, 2), (0, 2, 3)):
            pos.append(q[list(tri)])
            uv.append(sq[list(tri)])
            nrm.append(np.repeat(n[None], 3, axis=0))
    uva, _ = seams.find_seams(np.array(pos), np.array(uv), np.array(nrm))
    assert len(uva) == 12
    # Every cube edge is a 90-degree crease: none is smooth.
    uva, _ = seams.find_seams(np.array(pos), np.array(uv), np.array(nrm), max_normal_angle=1.0)
    assert len(uva) == 0


def test_blending_makes_the_two_sides_agree_and_leaves_other_texels_alone():
    p, uv = _two_islands()
    res = (64, 64)
    img = np.zeros(res + (1,), dtype=np.float32)
    img[:, 32:] = 1.0  # side A reads 0, side B reads 1: a jump of 1 along the seam
    uva, uvb = seams.find_seams(p, uv)
    samples = seams.sample_seams(uva, uvb, res)
    assert seams.seam_jumps(img, samples).min() > 0.99
    out = seams.blend_seams(img, samples)
    assert seams.seam_jumps(out, samples).max() < 1e-3
    # The agreed value lies between the sides; texels far from the seam keep theirs.
    mid = seams.bilinear(out.astype(float), samples.a)
    assert np.all((mid > 0.3) & (mid < 0.7))
    assert out[5, 20, 0] == 0.0 and out[60, 10, 0] == 0.0 and out[5, 60, 0] == 1.0


def test_no_seam_no_change():
    p, uv = _two_islands()
    uv[1] = np.array([[0.05, 0.05], [0.45, 0.45], [0.05, 0.45]])  # welded: one island
    uva, uvb = seams.find_seams(p, uv)
    assert len(uva) == 0
    img = np.random.default_rng(1).random((16, 16, 3)).astype(np.float32)
    out = seams.blend_seams(img, seams.sample_seams(uva, uvb, (16, 16)))
    assert np.array_equal(out, img)


def _bilinear_row(x, y, h, w):
    """The weights (h * w,) of a bilinear lookup at texel coordinates (x, y)
    well inside an h x w image (texel centres at integer + 0.5)."""
    fx, fy = x - 0.5, y - 0.5
    i, j = int(np.floor(fx)), int(np.floor(fy))
    tx, ty = fx - i, fy - j
    row = np.zeros(h * w)
    for dj, di, wt in ((0, 0, (1 - tx) * (1 - ty)), (0, 1, tx * (1 - ty)), (1, 0, (1 - tx) * ty), (1, 1, tx * ty)):
        row[(j + dj) * w + i + di] += wt
    return row


@pytest.mark.parametrize("n", [1, 3])
def test_blending_is_the_least_change_that_makes_the_sides_agree(n):
    """Against the closed form: with A's rows side A's bilinear weights minus
    side B's, the change of least norm that zeroes A v is -Aᵀ (A Aᵀ)⁺ A v0.
    Conjugate gradients reach it in as many iterations as there are
    constraints (three here, coupled: their footprints share texels)."""
    h, w = 12, 16
    img = np.random.default_rng(3).uniform(0.0, 1.0, (h, w, 2)).astype(np.float32)
    a = np.array([[3.3, 4.6], [4.1, 4.9], [3.7, 5.8]])[:n]
    b = np.array([[11.2, 6.3], [11.9, 6.1], [12.6, 7.4]])[:n]
    samples = seams.SeamSamples(a, b, np.zeros(n, dtype=np.int64), (h, w))
    rows = np.stack([_bilinear_row(*p, h, w) - _bilinear_row(*q, h, w) for p, q in zip(a, b)])
    assert np.allclose(rows @ img.reshape(h * w, 2), seams.bilinear(img, a) - seams.bilinear(img, b))
    v0 = img.reshape(h * w, 2).astype(np.float64)
    want = v0 - rows.T @ np.linalg.pinv(rows @ rows.T) @ (rows @ v0)
    out = seams.blend_seams(img, samples, iterations=n, tolerance=0.0)
    assert np.abs(out.reshape(h * w, 2) - want).max() < 2e-6
    assert np.abs(want - v0).max() > 0.05  # the sides differed: there was something to change


def test_texel_jumps_of_a_one_channel_image_are_its_neighbour_differences():
    img = np.array([[0.0, 1.0, 3.0], [2.0, 2.0, 2.0]])
    mask = np.ones(img.shape, bool)
    want = sorted([1.0, 2.0, 0.0, 0.0] + [2.0, 1.0, 1.0])  # across each row, then down each column
    assert sorted(seams.texel_jumps(img, mask)) == want
    assert sorted(seams.texel_jumps(img[:, :, None], mask)) == want


def test_texel_jumps_away_from_points_leave_out_each_points_square():
    # Radius 1: the 3 x 3 texels around each point are left out, no others.
    img = np.arange(64.0).reshape(8, 8) ** 1.5
    mask = np.ones(img.shape, bool)
    kept = mask.copy()
    kept[2:5, 1:4] = False  # around (2.5, 3.5): column 2, row 3
    want = sorted(seams.texel_jumps(img, kept))
    got = sorted(seams.texel_jumps(img, mask, away_from=np.array([[2.5, 3.5]]), radius=1))
    assert got == want


def test_seam_samples_follow_the_longer_side():
    # per_texel samples per texel of the longer side, whichever side it is.
    long_side = np.array([[[0.1, 0.1], [0.6, 0.1]]])  # 5 texels at 10 x 10
    short_side = np.array([[[0.1, 0.8], [0.2, 0.8]]])  # 1 texel
    for a, b in ((long_side, short_side), (short_side, long_side)):
        assert len(seams.sample_seams(a, b, (10, 10), per_texel=3.0).edge) == 15


def test_blending_is_the_same_at_any_brightness():
    # The solver's stopping rule is relative to the jumps: a picture 10^7
    # times dimmer is blended alike (to float rounding).
    h, w = 12, 16
    img = np.random.default_rng(3).uniform(0.0, 1.0, (h, w, 2))
    a = np.array([[3.3, 4.6], [4.1, 4.9], [3.7, 5.8]])
    b = np.array([[11.2, 6.3], [11.9, 6.1], [12.6, 7.4]])
    samples = seams.SeamSamples(a, b, np.zeros(3, dtype=np.int64), (h, w))
    bright = seams.blend_seams(img, samples)
    dim = seams.blend_seams(img * 1e-7, samples)
    assert np.abs(dim * 1e7 - bright).max() < 1e-6 * np.abs(bright).max()
    assert np.abs(bright - img).max() > 0.05  # there was something to blend
