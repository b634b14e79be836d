"""An emission image on a light's faces (core/emission_texture.py) through Section 4's cubature path.

References are independent of the code under test: box means by dense
sampling of the texel grid, and the irradiance of a square screen showing a
piecewise-constant picture by a dense midpoint integral of
L(x) cos cos / (pi r^2) over texel-aligned cells (each cell inside one
texel, the texel's value read straight from the array), with the
visibility of every cell's segment (an analytic sphere occluder).
"""
import numpy as np
import pytest

from penumbra.core import emission_texture as et
from penumbra.core.emission_texture import EmissionTexture, affine_uv_maps, srgb_to_linear
from penumbra.core.light import PolygonLight
from penumbra.core.settings import Settings
from penumbra.core.shade import shade_light, unshadowed_light
from penumbra.core.visibility.interface import Unoccluded
from penumbra.dev.analytic_visibility import SphereOccluders

W, H = 8, 4  # the picture's texels
RNG = np.random.default_rng(7)
PICTURE = RNG.uniform(0.0, 3.0, (H, W, 3))
PICTURE[:, ::3] *= 0.05  # dark bars: strong contrast

# A 1.6 x 0.8 m screen at z = 1 facing down, two triangles, UV (0..1) over it.
CORNERS = np.array([[-0.8, -0.4, 1.0], [0.8, -0.4, 1.0], [0.8, 0.4, 1.0], [-0.8, 0.4, 1.0]])
CORNER_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
TRIS = ([0, 2, 1], [0, 3, 2])  # clockwise seen from +z: the normal points down (one-sided tests)


def _screen(extension="EXTEND", interpolation="Closest", picture=PICTURE, uv_scale=1.0, one_sided=True):
    uv = affine_uv_maps(CORNERS[list(TRIS)], CORNER_UV[list(TRIS)] * uv_scale)
    return PolygonLight("screen", CORNERS, TRIS, np.ones((2, 3)), one_sided=one_sided,
                        emission_image=picture, emission_uv=uv, emission_extension=extension,
                        emission_interpolation=interpolation)


def _reference(points, normals, vis, picture=PICTURE, uv_scale=1.0, per_texel=40):
    """Dense midpoint integral over texel-aligned cells of the screen (REPEAT
    and EXTEND agree for uv_scale <= 1; REPEAT tiles it for larger)."""
    nx, ny = int(round(W * uv_scale)) * per_texel, int(round(H * uv_scale)) * per_texel
    cu, cv = (np.arange(nx) + 0.5) / nx, (np.arange(ny) + 0.5) / ny
    gu, gv = np.meshgrid(cu, cv)
    xs = np.stack([-0.8 + 1.6 * gu.ravel(), -0.4 + 0.8 * gv.ravel(), np.ones(gu.size)], axis=1)
    tu = np.floor(gu.ravel() * uv_scale * W).astype(int) % W
    tv = np.floor(gv.ravel() * uv_scale * H).astype(int) % H
    rad = picture[tv, tu]
    da = 1.6 * 0.8 / (nx * ny)
    un = np.zeros((len(points), 3))
    sh = np.zeros((len(points), 3))
    for i, (p, n) in enumerate(zip(points, normals)):
        r = xs - p
        r2 = np.einsum("ij,ij->i", r, r)
        w = np.maximum(r @ n, 0) * np.maximum(r[:, 2], 0) / (np.pi * r2 * r2) * da
        seen = ~vis.occluded(np.broadcast_to(p, xs.shape), xs)
        un[i] = (w[:, None] * rad).sum(axis=0)
        sh[i] = ((w * seen)[:, None] * rad).sum(axis=0)
    return un, sh


def _row(n=36, height=0.0):
    x = np.linspace(-1.4, 1.4, n)
    pts = np.stack([x, np.full(n, 0.07), np.full(n, height)], axis=1)
    nrm = np.tile([0.0, 0.2, 1.0], (n, 1)) / np.linalg.norm([0.0, 0.2, 1.0])
    return pts, nrm, np.arange(n, dtype=np.int64), np.arange(n, dtype=np.int64) - 1


def _cycles_texel(extension, i, j):
    """Texel values at integer indices with Cycles' extension (CLIP: black outside)."""
    inside = (i >= 0) & (i < W) & (j >= 0) & (j < H)
    if extension == "REPEAT":
        i, j = i % W, j % H
    elif extension == "MIRROR":
        i, j = i % (2 * W), j % (2 * H)
        i, j = np.where(i >= W, 2 * W - 1 - i, i), np.where(j >= H, 2 * H - 1 - j, j)
    i, j = np.clip(i, 0, W - 1), np.clip(j, 0, H - 1)
    val = PICTURE[j, i]
    return np.where(inside[..., None], val, 0.0) if extension == "CLIP" else val


def _cycles_lookup(extension, interpolation, x, y):
    """Cycles' image lookup at texel coordinates (x, y) = (u W, v H): Closest
    reads the texel under the point, Linear blends the four texels whose
    centres (i + 1/2) surround it."""
    if interpolation == "Closest":
        return _cycles_texel(extension, np.floor(x).astype(int), np.floor(y).astype(int))
    xc, yc = x - 0.5, y - 0.5
    i, j = np.floor(xc).astype(int), np.floor(yc).astype(int)
    tx, ty = (xc - i)[..., None], (yc - j)[..., None]
    t = lambda a, b: _cycles_texel(extension, a, b)  # noqa: E731
    val = (1 - ty) * ((1 - tx) * t(i, j) + tx * t(i + 1, j)) + ty * ((1 - tx) * t(i, j + 1) + tx * t(i + 1, j + 1))
    if extension == "CLIP":
        # Cycles still blends the edge texels with black for half a texel
        # outside the image; Penumbra's table stops at the image's edge (a
        # strip 1/W of the image wide, dimmer than half the edge: left out).
        val = np.where(((x >= 0) & (x <= W) & (y >= 0) & (y <= H))[..., None], val, 0.0)
    return val


@pytest.mark.parametrize("extension", ["REPEAT", "EXTEND", "CLIP", "MIRROR"])
@pytest.mark.parametrize("interpolation", ["Closest", "Linear"])
def test_box_and_triangle_means_match_dense_sampling_of_cycles_lookup(extension, interpolation):
    tex = EmissionTexture(PICTURE, np.array([[[1.0, 0, 0, 0], [0, 1.0, 0, 0]]]), extension, interpolation)
    cells = tex.texel_size[0] / W  # cells per texel of the looked-up picture (Linear: supersampled)
    rng = np.random.default_rng(3)
    u, v, width = rng.uniform(-1.3, 2.3, 30), rng.uniform(-1.3, 2.3, 30), rng.uniform(0.6, 7.0, 30)
    got = tex.box_mean(u, v, width * cells)
    s = (np.arange(600) + 0.5) / 600 - 0.5
    for k in range(30):
        gx, gy = np.meshgrid(u[k] * W + s * width[k], v[k] * H + s * width[k])
        np.testing.assert_allclose(got[k], _cycles_lookup(extension, interpolation, gx, gy).mean(axis=(0, 1)),
                                   atol=3e-3 * PICTURE.max())
    # Exact triangle means (Green's theorem), world = UV here.
    tri = np.zeros((12, 3, 3))
    tri[:, :, :2] = rng.uniform(-0.4, 1.4, (12, 3, 2))
    tri[6:, :, :2] = 0.4 + 0.3 * (tri[6:, :, :2] - 0.5)  # smaller ones too (a texel or two)
    means = tex.triangle_means(np.zeros(12, dtype=int), tri)
    # Linear tables the bilinear picture as cells of 1/8 texel: within
    # 1 % of the picture's range on triangles of a texel or more.
    tol = (3e-3 if interpolation == "Closest" else 1e-2) * PICTURE.max()
    a, b = np.meshgrid((np.arange(500) + 0.5) / 500, (np.arange(500) + 0.5) / 500)
    a, b = a[a + b < 1], b[a + b < 1]
    for k in range(12):
        p = tri[k, :, :2]
        x = p[0] + a[:, None] * (p[1] - p[0]) + b[:, None] * (p[2] - p[0])
        want = _cycles_lookup(extension, interpolation, x[:, 0] * W, x[:, 1] * H).mean(axis=0)
        np.testing.assert_allclose(means[k], want, atol=tol)


def test_point_lookups_are_cycles_closest_and_bilinear_texels():
    tex_c = EmissionTexture(PICTURE, np.zeros((1, 2, 4)), "EXTEND", "Closest")
    tex_l = EmissionTexture(PICTURE, np.zeros((1, 2, 4)), "EXTEND", "Linear")
    x, y = 3.3, 2.6  # texel units; Cycles' texel centres at i + 0.5
    np.testing.assert_allclose(tex_c.box_mean(np.array([x / W]), np.array([y / H]), 0.0)[0], PICTURE[2, 3])
    # Linear: the picture is tabled as cells of 1/8 texel; a point reads its cell.
    x, y = 3 + 2.5 / 8, 2 + 4.5 / 8  # a cell centre
    i, j, tx, ty = 2, 2, x - 2.5, y - 2.5
    bil = ((1 - tx) * (1 - ty) * PICTURE[j, i] + tx * (1 - ty) * PICTURE[j, i + 1]
           + (1 - tx) * ty * PICTURE[j + 1, i] + tx * ty * PICTURE[j + 1, i + 1])
    np.testing.assert_allclose(tex_l.box_mean(np.array([x / W]), np.array([y / H]), 0.0)[0], bil, rtol=1e-12)


@pytest.mark.parametrize("extension", ["REPEAT", "MIRROR", "EXTEND", "CLIP"])
def test_closest_point_lookups_off_the_picture_follow_the_extension(extension):
    tex = EmissionTexture(PICTURE, np.zeros((1, 2, 4)), extension, "Closest")
    x = np.array([11.3, -2.7, 17.9, 3.2])  # texel units, off the picture but the last
    y = np.array([-1.4, 6.2, 9.8, 2.5])
    np.testing.assert_allclose(tex.box_mean(x / W, y / H, np.zeros(4)), _cycles_lookup(extension, "Closest", x, y))


def test_texels_per_area_is_the_pictures_texels_over_the_faces_area():
    # The 1.6 x 0.8 m screen shows the W x H picture once (twice over each
    # axis at uv_scale 2): W H / 1.28 texels per square metre (4 times that).
    for scale in (1.0, 2.0):
        uv = affine_uv_maps(CORNERS[list(TRIS)], CORNER_UV[list(TRIS)] * scale)
        tex = EmissionTexture(PICTURE, uv, "REPEAT", "Closest")
        np.testing.assert_allclose(tex.texels_per_area(np.array([0, 1])), W * H * scale ** 2 / 1.28, rtol=1e-12)


def test_srgb_decoding_is_the_standard_curve():
    np.testing.assert_allclose(srgb_to_linear(np.array([0.0, 0.04045, 0.5, 1.0])),
                               [0.0, 0.04045 / 12.92, 0.21404114, 1.0], rtol=1e-6)


def test_face_radiance_is_the_pictures_mean_and_levels_follow_its_detail():
    light = _screen()
    # Each triangle covers half the picture (split by the diagonal u = v): its mean, densely.
    s = (np.arange(400) + 0.5) / 400
    gu, gv = np.meshgrid(s, s)
    vals = PICTURE[np.floor(gv * H).astype(int), np.floor(gu * W).astype(int)]
    tri_mean = np.stack([vals[gv < gu].mean(axis=0), vals[gv >= gu].mean(axis=0)])
    np.testing.assert_allclose(light.radiance, tri_mean, rtol=0.02)
    assert light.textured
    flat = _screen(picture=np.full((H, W, 3), 0.7))
    np.testing.assert_allclose(flat.radiance, 0.7, rtol=1e-9)
    assert np.all(flat.texture_levels == 0)
    big = RNG.uniform(0.0, 1.0, (64, 128, 3))
    assert np.all(_screen(picture=big).texture_levels > np.max(light.texture_levels) - 1)
    assert np.all(_screen(picture=big).texture_levels >= 2)


@pytest.mark.parametrize("extension, interpolation, uv_scale", [
    ("EXTEND", "Closest", 1.0), ("REPEAT", "Closest", 2.0)])
def test_unoccluded_screen_matches_the_dense_integral(extension, interpolation, uv_scale):
    light = _screen(extension, interpolation, uv_scale=uv_scale)
    pts, nrm, q, prev = _row()
    r = shade_light(pts, nrm, light, Unoccluded(), Settings(), q, prev)
    ref_un, _ = _reference(pts, nrm, Unoccluded(), uv_scale=uv_scale)
    err = np.abs(r.unshadowed - ref_un).max(axis=0) / ref_un.max(axis=0)
    print(extension, uv_scale, "max error / max", err)
    # (Measured: 4e-6 with texel edges on the sub-triangles' edges; 0.6 %
    # with 64 texels per triangle off them, the picture varying within
    # each sub-triangle at the subdivision cap.)
    assert np.all(err < 0.01)
    np.testing.assert_allclose(unshadowed_light(pts, nrm, light), r.unshadowed)
    # The picture matters: its face means alone are off by more.
    mean_only = PolygonLight("m", CORNERS, TRIS, light.radiance, one_sided=True)
    m = shade_light(pts, nrm, mean_only, Unoccluded(), Settings(), q, prev).unshadowed
    assert np.abs(m - ref_un).max() > 4 * np.abs(r.unshadowed - ref_un).max()


def test_a_textured_quad_face_is_the_two_triangle_screen():
    # The screen as one quad face (its UV map: the affine map of any three
    # corners, the UVs being affine over it): the same dense reference.
    quad = [0, 3, 2, 1]  # clockwise seen from +z, as TRIS
    uv = affine_uv_maps(CORNERS[quad[:3]][None], CORNER_UV[quad[:3]][None])
    light = PolygonLight("screen", CORNERS, (quad,), np.ones((1, 3)), one_sided=True, emission_image=PICTURE,
                         emission_uv=uv, emission_extension="EXTEND", emission_interpolation="Closest")
    pts, nrm, q, prev = _row()
    r = shade_light(pts, nrm, light, Unoccluded(), Settings(), q, prev)
    ref_un, _ = _reference(pts, nrm, Unoccluded())
    assert np.all(np.abs(r.unshadowed - ref_un).max(axis=0) / ref_un.max(axis=0) < 0.01)


def test_partly_blocked_screen_matches_the_dense_integral():
    occ = SphereOccluders(np.array([[0.1, 0.0, 0.5]]), np.array([0.2]))
    light = _screen()
    pts, nrm, q, prev = _row()
    ref_un, ref_sh = _reference(pts, nrm, occ)
    pen = (ref_sh[:, 0] > 0.02 * ref_un[:, 0]) & (ref_sh[:, 0] < 0.98 * ref_un[:, 0])
    assert pen.sum() > 10
    # The default preset: within 2.5 % of the brightest point (its visible
    # polygon alone is off by 1.2 % for a uniform screen here) ...
    r = shade_light(pts, nrm, light, occ, Settings(), q, prev)
    err = np.abs(r.shadowed - ref_sh).max(axis=0) / ref_un.max(axis=0)
    print("shadowed max error / max", err)
    assert np.all(err < 0.025)
    # ... and the high preset converges (measured 0.2-0.4 %).
    high = shade_light(pts, nrm, light, occ, Settings.preset("high"), q, prev)
    assert np.all(np.abs(high.shadowed - ref_sh).max(axis=0) / ref_un.max(axis=0) < 0.006)


def test_a_flat_picture_is_the_uniform_light():
    pts, nrm, q, prev = _row(16)
    occ = SphereOccluders(np.array([[0.1, 0.0, 0.5]]), np.array([0.2]))
    flat = _screen(picture=np.full((H, W, 3), 0.7))
    uniform = PolygonLight("u", CORNERS, TRIS, np.full((2, 3), 0.7), one_sided=True)
    a = shade_light(pts, nrm, flat, occ, Settings(), q, prev)
    b = shade_light(pts, nrm, uniform, occ, Settings(), q, prev)
    np.testing.assert_allclose(a.shadowed, b.shadowed, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(a.tests, b.tests)


@pytest.mark.parametrize("kwargs, match", [
    (dict(emission_image=np.ones((2, 2, 3))), "come together"),
    (dict(emission_image=np.ones((2, 2)), emission_uv=np.zeros((2, 2, 4))), r"\(H, W, 3\)"),
    (dict(emission_image=-np.ones((2, 2, 3)), emission_uv=np.zeros((2, 2, 4))), "non-negative"),
    (dict(emission_image=np.ones((2, 2, 3)), emission_uv=np.zeros((3, 2, 4))), "one map per face"),
    (dict(emission_image=np.ones((2, 2, 3)), emission_uv=np.full((2, 2, 4), np.inf)), "finite"),
    (dict(emission_image=np.ones((2, 2, 3)), emission_uv=np.zeros((2, 2, 4)), emission_extension="WRAP"),
     "extension"),
    (dict(emission_image=np.ones((2, 2, 3)), emission_uv=np.zeros((2, 2, 4)), emission_interpolation="x"),
     "interpolation"),
])
def test_bad_emission_images_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PolygonLight("screen", CORNERS, TRIS, np.ones((2, 3)), **kwargs)


def test_srgb_texels_are_decoded_after_bilinear_interpolation_as_cycles_does():
    """Cycles' ``svm_image_texture`` interpolates byte sRGB texels and decodes
    the result: across a black-white edge the light is less than the linear
    blend's. Reference: that formula sampled densely, averaged over boxes."""
    enc = np.zeros((2, 4, 3))
    enc[:, 2:] = 1.0  # black | white, encoded
    enc[1, :, 2] = 0.5
    tex = EmissionTexture(enc, np.zeros((1, 2, 4)), "EXTEND", "Linear", srgb=True, strength=2.0)

    def cycles(x, y):  # texel units, centres at i + 0.5, edge texels extended
        xc, yc = np.clip(x - 0.5, 0, 3), np.clip(y - 0.5, 0, 1)
        i, j = np.minimum(np.floor(xc).astype(int), 2), np.minimum(np.floor(yc).astype(int), 0)
        tx, ty = (xc - i)[..., None], (yc - j)[..., None]
        v = ((1 - ty) * ((1 - tx) * enc[j, i] + tx * enc[j, i + 1])
             + ty * ((1 - tx) * enc[j + 1, i] + tx * enc[j + 1, i + 1]))
        return 2.0 * srgb_to_linear(v)

    s = (np.arange(400) + 0.5) / 400 - 0.5
    # (The point sample sits at a sample's centre: between samples it takes the nearest.)
    for u, v, width in [(0.5, 0.5, 1.0), (0.45, 0.3, 0.5), (0.6, 0.7, 2.0), (0.5 + 1 / 64, 0.5 + 1 / 32, 0.0)]:
        span = max(width, 1e-9)
        gx, gy = np.meshgrid(u * 4 + s * span, v * 2 + s * span)
        want = cycles(gx, gy).mean(axis=(0, 1))
        # ``box_mean`` takes widths in the texels it looks up (this image's are supersampled).
        got = tex.box_mean(np.array([u]), np.array([v]), np.array([width * tex.texel_size[0] / 4]))[0]
        np.testing.assert_allclose(got, want, atol=0.01 * 2.0)
    # The edge is darker than a linear blend of the decoded texels would be.
    lin = EmissionTexture(2.0 * srgb_to_linear(enc), np.zeros((1, 2, 4)), "EXTEND", "Linear")
    u, v = np.array([0.5]), np.array([0.25])
    assert tex.box_mean(u, v, tex.texel_size[0] / 4)[0, 0] < 0.75 * lin.box_mean(u, v, 1.0)[0, 0]
    # Closest: a texel's decoded value.
    near = EmissionTexture(enc, np.zeros((1, 2, 4)), "EXTEND", "Closest", srgb=True, strength=2.0)
    np.testing.assert_allclose(near.box_mean(np.array([0.6]), np.array([0.8]), 0.0)[0], 2.0 * srgb_to_linear(enc[1, 2]))


def test_a_textured_light_gives_the_same_bytes_however_the_points_are_chunked(monkeypatch):
    from penumbra.core.integrate import cubature

    occ = SphereOccluders(np.array([[0.1, 0.0, 0.5]]), np.array([0.2]))
    light = _screen(extension="REPEAT", interpolation="Linear", uv_scale=2.0)
    pts, nrm, q, prev = _row()
    whole = shade_light(pts, nrm, light, occ, Settings(), q, prev)
    # A chunk's cubature blocks hold as many pieces as its largest polygon
    # and split level allow, so another chunk of the same points cuts them
    # elsewhere: no point's sum may depend on where.
    monkeypatch.setattr(cubature, "CUBATURE_BLOCK", 37)
    small = shade_light(pts, nrm, light, occ, Settings(), q, prev)
    assert np.array_equal(small.shadowed, whole.shadowed) and np.array_equal(small.unshadowed, whole.unshadowed)


@pytest.mark.parametrize("extension", ["REPEAT", "MIRROR"])
def test_a_picture_tiled_many_times_walks_few_rows_and_keeps_its_mean(monkeypatch, extension):
    """A tiled UV map (a triangle spanning some forty periods of a 16 x 16
    picture): the exact mean walks at most ROW_CAP rows of a reduced level
    per edge, not every row of every period, and still matches dense
    sampling of Cycles' lookup."""

    pic = np.random.default_rng(11).uniform(0.0, 2.0, (16, 16, 3))
    pic[:, ::4] *= 0.1
    tex = EmissionTexture(pic, np.array([[[1.0, 0, 0, 0], [0, 1.0, 0, 0]]]), extension, "Closest")
    calls = []
    row_fg = et._RowTables.row_fg
    monkeypatch.setattr(et._RowTables, "row_fg", lambda self, j, x: calls.append(1) or row_fg(self, j, x))
    tri = np.array([[[0.1, 0.2, 0.0], [37.3, 1.1, 0.0], [5.2, 41.7, 0.0]]])
    got = tex.triangle_means(np.zeros(1, dtype=int), tri)[0]
    assert len(calls) <= 3 * 3 * et.ROW_CAP  # three edges, three lookups per row walked
    a, b = np.meshgrid((np.arange(1500) + 0.5) / 1500, (np.arange(1500) + 0.5) / 1500)
    a, b = a[a + b < 1], b[a + b < 1]
    p = tri[0, :, :2]
    x = p[0] + a[:, None] * (p[1] - p[0]) + b[:, None] * (p[2] - p[0])
    i, j = np.floor(x[:, 0] * 16).astype(int), np.floor(x[:, 1] * 16).astype(int)
    if extension == "MIRROR":
        i, j = i % 32, j % 32
        i, j = np.where(i >= 16, 31 - i, i), np.where(j >= 16, 31 - j, j)
    want = pic[j % 16, i % 16].mean(axis=0)
    np.testing.assert_allclose(got, want, rtol=0.01)


@pytest.mark.parametrize("extension", et.EXTENSIONS)
def test_the_tables_stay_within_the_texel_budget(monkeypatch, extension):
    """Supersampled for Linear and tiled 2 x 2 for MIRROR, the picture the
    tables hold has at most MAX_TEXELS cells (a smaller budget here, so the
    test is quick)."""
    monkeypatch.setattr(et, "MAX_TEXELS", 1 << 10)
    img = np.random.default_rng(5).uniform(0.0, 1.0, (16, 16, 3))
    tex = et.EmissionTexture(img, np.full((1, 2, 4), np.nan), extension=extension, interpolation="Linear")
    columns, rows = tex.period
    assert columns * rows <= 1 << 10
