"""A bake split into tiles and merged (``pipeline/tiles.py``, ``pipeline/merge.py``).

The reference is a one-machine bake of the same Fig. 7 scene with the same
seed: the merged files must be the same bytes, the stats the same numbers
(all but the timings). Partials that do not belong together are refused,
naming the file, and nothing is written.
"""
import os

import numpy as np
import pytest
from bake_files import same_file, stats_without_timings

bpy = pytest.importorskip("bpy")

from penumbra.dev import demo  # noqa: E402
from penumbra.pipeline import tiles  # noqa: E402
from penumbra.pipeline.lightmap_job import BakeError, LightmapJob  # noqa: E402
from penumbra.pipeline.merge import MergeJob, find_partials  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402

RES = 64


def _request(out, **kw):
    # chunk_points 1024 at 64²: bands of 16 rows, which the tiles of 3 cut.
    return BakeRequest(**{"objects": ["Floor"], "resolution": RES, "write_images": False, "seed": 3,
                          "chunk_points": 1024, "workers": 1, "output_dir": str(out), **kw})


def _bake_tiles(out, n, **kw):
    paths = []
    for i in range(1, n + 1):
        job = tiles.TileJob(bpy.context, _request(out, tile=f"{i}/{n}", **kw))
        paths += job.run().files
    return paths


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    demo.build_fig7_scene("triangle")
    out = tmp_path_factory.mktemp("whole")
    LightmapJob(bpy.context, _request(out)).run()
    return out


def test_tiles_merge_to_the_bytes_of_a_whole_bake(whole, tmp_path):
    paths = _bake_tiles(tmp_path, 3)
    assert [os.path.basename(p) for p in paths] == [f"Scene_tile_{i}_of_3.npz" for i in (1, 2, 3)]
    assert find_partials(str(tmp_path), "Scene") == sorted(paths)
    assert not (tmp_path / "Floor_shadow.exr").exists()  # a tile writes only its partial
    outcome = MergeJob(bpy.context, paths).run()
    assert sorted(os.path.basename(f) for f in outcome.files) == ["Floor_shadow.exr", "Scene_stats.json"]
    assert same_file(tmp_path / "Floor_shadow.exr", whole / "Floor_shadow.exr")
    assert stats_without_timings(tmp_path / "Scene_stats.json") == stats_without_timings(whole / "Scene_stats.json")


def test_a_tile_holds_exactly_its_rows_of_the_whole_bake(whole, tmp_path):
    """Tile 2 of 3 (rows 21..42) against the undilated whole bake's rows."""
    job = LightmapJob(bpy.context, _request("", write_images=False, output_dir=""))
    while not job.step():
        pass
    undilated = job.receivers[0].images["Floor/shadow"]
    (path,) = tiles.TileJob(bpy.context, _request(tmp_path, tile="2/3")).run().files
    arrays = tiles.read_arrays(path)
    a, b = tiles.tile_rows(RES, 2, 3)
    assert (a, b) == (21, 42)
    assert np.array_equal(arrays["image_0_0"], undilated[a:b])
    assert np.array_equal(arrays["mask_0"], job.receivers[0].mask[a:b])


def test_tile_strings_are_checked():
    assert tiles.parse_tile("2/8") == (2, 8) and tiles.parse_tile(" 1 / 1 ") == (1, 1)
    for bad in ("0/4", "5/4", "2", "a/b", "1/0", f"1/{tiles.MAX_TILES + 1}"):
        with pytest.raises(ValueError, match="tile"):
            tiles.parse_tile(bad)
    assert [tiles.tile_rows(10, i, 4) for i in (1, 2, 3, 4)] == [(0, 2), (2, 5), (5, 7), (7, 10)]
    assert tiles.tile_rows(2, 1, 3) == (0, 0)  # more tiles than rows: an empty tile


def _listing(folder):
    return sorted(os.listdir(folder))


def _refused(paths, match, folder):
    before = _listing(folder)
    with pytest.raises(BakeError, match=match):
        MergeJob(bpy.context, paths).run()
    assert _listing(folder) == before  # nothing written


def test_partials_that_do_not_belong_together_are_refused(whole, tmp_path):
    paths = _bake_tiles(tmp_path, 2)
    _refused(paths[:1], r"1 of 2 tiles missing \(2/2\); bake them before merging", tmp_path)
    _refused([paths[0], paths[0], paths[1]], r"tile 1/2 is given 2 times", tmp_path)
    other = tmp_path / "seed"
    other.mkdir()
    (seed9,) = [p for p in _bake_tiles(other, 2, seed=9) if p.endswith("_2_of_2.npz")]
    _refused([paths[0], seed9], r"was baked with seed 9 \(not 3\) than .*same settings and seed", tmp_path)
    split = tmp_path / "split"
    split.mkdir()
    three = _bake_tiles(split, 3)
    _refused([paths[0], three[1]], r"is tile 2/3 but .* is tile 1/2: they come from different splits", tmp_path)
    bogus = tmp_path / "bogus.npz"
    bogus.write_bytes(b"not a partial")
    _refused([str(bogus)], r"bogus.npz is not a Penumbra partial result", tmp_path)
    _refused([], r"no partial results to merge", tmp_path)


def test_a_scene_changed_since_the_tiles_is_refused(tmp_path):
    demo.build_fig7_scene("triangle")
    paths = _bake_tiles(tmp_path, 2)
    bpy.data.objects["Sphere"].location.x += 0.05
    try:
        _refused(paths, r"the scene in this file differs from the one the tiles were baked from", tmp_path)
    finally:
        demo.build_fig7_scene("triangle")


def test_a_merge_refuses_existing_files_before_reading_tiles(whole, tmp_path):
    paths = _bake_tiles(tmp_path, 2)
    (tmp_path / "Floor_shadow.exr").write_bytes(b"keep me")
    _refused(paths, r"Floor_shadow.exr already exists", tmp_path)
    assert (tmp_path / "Floor_shadow.exr").read_bytes() == b"keep me"
    MergeJob(bpy.context, paths, overwrite=True).run()
    assert same_file(tmp_path / "Floor_shadow.exr", whole / "Floor_shadow.exr")


def test_a_tile_refuses_to_replace_its_partial(tmp_path):
    demo.build_fig7_scene("triangle")
    tiles.TileJob(bpy.context, _request(tmp_path, tile="1/2")).run()
    with pytest.raises(BakeError, match=r"Scene_tile_1_of_2.npz already exists"):
        tiles.TileJob(bpy.context, _request(tmp_path, tile="1/2"))
    with pytest.raises(BakeError, match="camera pass bakes on one machine"):
        tiles.TileJob(bpy.context, _request(tmp_path, camera=True, tile="1/2"))


def test_command_line_flags_for_tiles_dask_and_merge(capsys, tmp_path):
    from penumbra.ui import cli

    args = cli.parse_args(["x.blend", "--output", "/tmp/o", "--tile", " 2 / 8", "--dask", "tcp://10.0.0.5:8786"])
    assert (args.tile, args.dask) == ("2/8", "tcp://10.0.0.5:8786")
    for flags, needle in ((["--tile", "9/8"], "tile I/N needs 1 <= I <= N, got 9/8"),
                          (["--tile", "x"], "a tile is I/N"),
                          (["--dask", "http://a:1"], "a Dask address is tcp://HOST:PORT")):
        assert cli.main(["bake", "x.blend", "--output", str(tmp_path), *flags]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1
    assert cli.main(["merge", "x.blend"]) == 2  # --output is required
    assert "the following arguments are required: --output" in capsys.readouterr().err
    assert cli.main(["merge", str(tmp_path / "missing.blend"), "--output", str(tmp_path)]) == 1
    assert "cannot open" in capsys.readouterr().err
    assert cli.main(["help", "merge"]) == 0
    assert "--tiles N" in capsys.readouterr().out
