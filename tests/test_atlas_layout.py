"""Atlas layout (core/atlas_layout.py): rectangles sized by area and
density, disjoint on as few pages as fit, deterministic, refusals."""
import math

import pytest

from penumbra.core.atlas_layout import AUTO_FILL, RECT_PADDING, AtlasError, Footprint, auto_density, layout, page_count


def _unit(name, side_m, **kw):
    """A receiver of side_m x side_m metres whose UVs fill the unit square."""
    return Footprint(name, side_m * side_m, 1.0, (0.0, 0.0), (1.0, 1.0), **kw)


def test_rectangle_follows_area_and_density():
    # A 2 m square at 10 texels per metre spans 20 texels; 1 m: 10; plus padding.
    placed = {p.name: p for p in layout([_unit("big", 2.0), _unit("small", 1.0)], 256, density=10.0)}
    assert placed["big"].rect[2:] == (20 + 2 * RECT_PADDING,) * 2
    assert placed["small"].rect[2:] == (10 + 2 * RECT_PADDING,) * 2
    # The UV unit square lands inside the rectangle at that scale.
    big = placed["big"]
    assert big.scale * 256 == pytest.approx(20.0)
    x, y, _, _ = big.rect
    assert big.offset[0] * 256 == pytest.approx(x + RECT_PADDING)
    assert big.offset[1] * 256 == pytest.approx(y + RECT_PADDING)


def test_a_uv_box_off_the_origin_is_measured_on_each_axis():
    # UVs in u 0.1..0.9 and v 0.5..0.75 at 40 texels per UV unit: 32 x 10 texels, plus padding.
    fp = Footprint("strip", 1.0, 0.2, (0.1, 0.5), (0.9, 0.75), resolution=40)
    (placed,) = layout([fp], 64)
    assert placed.rect[2:] == (32 + 2 * RECT_PADDING, 10 + 2 * RECT_PADDING)


def test_per_object_density_and_resolution_override():
    placed = {p.name: p for p in layout([_unit("a", 1.0, density=30.0), _unit("b", 1.0, resolution=50),
                                         _unit("c", 1.0)], 256, density=10.0)}
    assert placed["a"].rect[2] == 30 + 2 * RECT_PADDING
    assert placed["b"].rect[2] == 50 + 2 * RECT_PADDING
    assert placed["c"].rect[2] == 10 + 2 * RECT_PADDING


def _overlap(a, b):
    ax, ay, aw, ah = a.rect
    bx, by, bw, bh = b.rect
    return a.page == b.page and ax < bx + bw and bx < ax + aw and ay < by + bh and by < ay + ah


def test_rectangles_are_disjoint_inside_pages_and_pages_are_few():
    fps = [_unit(f"r{i}", 0.5 + 0.37 * (i % 7)) for i in range(60)]
    placed = layout(fps, 128, density=20.0)
    for i, a in enumerate(placed):
        x, y, w, h = a.rect
        assert 0 <= x and 0 <= y and x + w <= 128 and y + h <= 128
        for b in placed[i + 1:]:
            assert not _overlap(a, b), (a, b)
    texels = sum(p.rect[2] * p.rect[3] for p in placed)
    lower_bound = math.ceil(texels / 128 ** 2)
    assert page_count(placed) <= lower_bound + 1


def test_layout_is_deterministic_whatever_the_order():
    fps = [_unit(f"r{i}", 0.3 + 0.11 * (i % 5)) for i in range(30)]
    a = {p.name: p for p in layout(fps, 128, density=25.0)}
    b = {p.name: p for p in layout(list(reversed(fps)), 128, density=25.0)}
    assert a == b


def test_automatic_density_fits_about_one_page():
    fps = [_unit(f"r{i}", 1.0 + i % 3) for i in range(12)]
    placed = layout(fps, 512)
    assert page_count(placed) == 1


def test_receiver_too_big_for_the_page_is_refused_by_name():
    with pytest.raises(AtlasError, match=r"'Floor' needs 404 x 404 texels.*256 x 256"):
        layout([_unit("Floor", 20.0), _unit("Cup", 0.1)], 256, density=20.0)


def test_bad_sizes_and_empty_receivers_are_refused():
    for size in (8, 15, 16.0, "16"):
        with pytest.raises(AtlasError, match="at least 16"):
            layout([_unit("a", 1.0)], size, density=1.0)
    assert page_count(layout([_unit("a", 1.0)], 16, density=1.0)) == 1
    with pytest.raises(AtlasError, match="no surface"):
        layout([Footprint("flat", 0.0, 1.0, (0, 0), (1, 1))], 256, density=1.0)


def test_automatic_density_gives_its_share_of_one_page():
    # Unit-square UVs: a side_m receiver at d texels per metre spans
    # (d side_m)^2 texels, one with resolution R spans R^2, one with its own
    # density D spans (D side_m)^2. Together: AUTO_FILL of the page.
    # A 1 m² receiver whose UVs fill a quarter of the unit square: 2 d
    # texels per UV unit over a 0.5 x 0.5 box, d^2 texels.
    quarter = Footprint("quarter", 1.0, 0.25, (0.0, 0.0), (0.5, 0.5))
    fps = [_unit("a", 2.0), _unit("b", 1.0), _unit("c", 0.5), quarter, _unit("fixed", 3.0, resolution=100),
           _unit("dense", 1.5, density=30.0)]
    d = auto_density(fps, 512)
    area = (d * 2.0) ** 2 + (d * 1.0) ** 2 + (d * 0.5) ** 2 + d ** 2 + 100 ** 2 + (30.0 * 1.5) ** 2
    assert area == pytest.approx(AUTO_FILL * 512 ** 2, rel=1e-12)


def test_a_receiver_exactly_the_page_size_fits():
    size = 64
    (placed,) = layout([_unit("full", 1.0, resolution=size - 2 * RECT_PADDING)], size)
    assert placed.rect == (0, 0, size, size)
    with pytest.raises(AtlasError, match="'over' needs 65 x 65 texels"):
        layout([_unit("over", 1.0, resolution=size + 1 - 2 * RECT_PADDING)], size)
    assert page_count([]) == 0
