"""pipeline/outputs.py: EXR/PNG through OpenImageIO or the built-in writer (orientation, bit
depths, channel names), atomic writes, overwrite refusal, name sanitising,
output planning and Image datablocks."""
import json
import os
import time

import numpy as np
import pytest

from penumbra.pipeline import outputs


def gradient(h=6, w=5, c=1):
    """Bottom-up image whose value grows with the row (v): row 0 darkest."""
    rows = np.linspace(0.0, 1.0, h, dtype=np.float32)[:, None, None]
    return np.broadcast_to(rows, (h, w, c)).copy()


def no_temp_files(folder):
    return [p for p in os.listdir(folder) if ".tmp" in p or p.startswith(".")] == []


def test_exr_round_trip_orientation_and_channel_names(tmp_path):
    bpy = pytest.importorskip("bpy")  # noqa: F841
    img = np.concatenate([gradient(c=1), 1.0 - gradient(c=1), gradient(c=1) * 0.5], axis=2)
    names = ("Sun Lamp", "Area.001", "window")
    p = outputs.write_image_file(tmp_path / "mask.exr", img, "exr", channel_names=names)
    back, got = outputs.read_image_file(p)
    assert sorted(got) == sorted(names)  # OpenEXR stores channels sorted by name
    for i, n in enumerate(names):
        np.testing.assert_allclose(back[..., got.index(n)], img[..., i], atol=1e-7)
    # In the file itself the first scanline is the top: v = 1, the brightest
    # (read by OpenEXR's own library, whichever writer Blender uses).
    import OpenEXR

    top = OpenEXR.File(str(p), separate_channels=True).channels()["Sun Lamp"].pixels
    assert top.dtype == np.float32
    assert top[0, 0] == 1.0 and top[-1, 0] == 0.0
    half = outputs.write_image_file(tmp_path / "half.exr", img, "exr", channel_names=names, half=True)
    chans = OpenEXR.File(str(half), separate_channels=True).channels()
    assert {str(c.pixels.dtype) for c in chans.values()} == {"float16"}
    assert outputs.read_image_file(half, with_formats=True)[2] == ("half",) * 3
    assert no_temp_files(tmp_path)


@pytest.mark.parametrize("writer", outputs.IMAGE_WRITERS)
@pytest.mark.parametrize("fmt", ["exr", "png"])
def test_the_same_pixels_written_twice_are_the_same_bytes(tmp_path, fmt, writer):
    # A second later, too: no write time in the file (OpenImageIO's EXR
    # writer stamps one unless told otherwise).
    pytest.importorskip("bpy")
    if writer == "oiio" and outputs.image_writer() != "oiio":
        pytest.skip("this Blender's Python has no OpenImageIO")
    img = gradient(c=3)
    a = outputs.write_image_file(tmp_path / f"a.{fmt}", img, fmt, writer=writer)
    time.sleep(1.1)
    b = outputs.write_image_file(tmp_path / f"b.{fmt}", img, fmt, writer=writer)
    assert a.read_bytes() == b.read_bytes()
    assert np.array_equal(outputs.read_image_file(a)[0], outputs.read_image_file(b)[0])


@pytest.mark.parametrize("depth", [8, 16])
def test_png_round_trip_is_linear_and_clamped(tmp_path, depth):
    pytest.importorskip("bpy")
    img = gradient(h=5, c=3)
    img[0, 0] = (-1.0, 2.0, 0.5)
    p = outputs.write_image_file(tmp_path / f"s{depth}.png", img, "png", bit_depth=depth)
    back, names = outputs.read_image_file(p)
    assert names == ("R", "G", "B") and back.shape == img.shape
    expected = np.clip(img, 0, 1)
    np.testing.assert_allclose(back, expected, atol=0.5 / (2 ** depth - 1) + 1e-6)
    assert back[-1, 0, 0] == 1.0 and back[1, 0, 0] < back[2, 0, 0]  # bottom-up again
    one = outputs.write_image_file(tmp_path / "grey.png", gradient(), "png")
    assert outputs.read_image_file(one)[0].shape == (6, 5, 1)
    assert no_temp_files(tmp_path)


def test_overwrite_refusal_keeps_original_bytes(tmp_path):
    pytest.importorskip("bpy")
    target = tmp_path / "shadow.exr"
    target.write_bytes(b"original")
    with pytest.raises(FileExistsError, match="already exists"):
        outputs.write_image_file(target, gradient(), "exr")
    with pytest.raises(FileExistsError):
        outputs.write_json(target, {"a": 1})
    assert target.read_bytes() == b"original" and no_temp_files(tmp_path)
    outputs.write_image_file(target, gradient(), "exr", overwrite=True)
    assert target.read_bytes() != b"original" and no_temp_files(tmp_path)


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="NaN"):
        outputs.write_image_file(tmp_path / "x.exr", np.full((2, 2), np.nan), "exr")
    with pytest.raises(ValueError, match="NaN"):
        outputs.write_json(tmp_path / "x.json", {"t": float("nan")})
    with pytest.raises(ValueError, match="4 channels"):
        outputs.write_image_file(tmp_path / "x.png", np.zeros((2, 2, 5)), "png")
    with pytest.raises(ValueError, match="channel names"):
        outputs.write_image_file(tmp_path / "x.exr", np.zeros((2, 2, 2)), "exr", channel_names=["a"])
    with pytest.raises(ValueError, match="format"):
        outputs.write_image_file(tmp_path / "x.tif", np.zeros((2, 2)), "tif")
    assert os.listdir(tmp_path) == []


def test_write_json_atomic_with_numpy_values(tmp_path):
    data = {"texels": np.int64(12), "time": np.float32(0.5), "mask": np.array([1, 2]), "ok": np.bool_(True)}
    p = outputs.write_json(tmp_path / "stats.json", data)
    assert json.loads(p.read_text()) == {"texels": 12, "time": 0.5, "mask": [1, 2], "ok": True}
    assert oct(p.stat().st_mode & 0o777) != oct(0o600) or os.umask(0o022) == 0o077
    assert no_temp_files(tmp_path)


@pytest.mark.parametrize("name, expected", [
    ("Floor", "Floor"),
    ("a/b\\c", "a_b_c"),
    ("../../etc/passwd", "____etc_passwd"),
    ("..", "_"),
    ("", "unnamed"),
    ("   ", "unnamed"),
    ("tab\there\x00", "tab_here_"),
    ("CON", "_CON"),
    ("nul.txt", "_nul.txt"),
    ("COM1", "_COM1"),
    ("Cube.001", "Cube.001"),
    ('what?<>:"|*', "what_______"),
    (".hidden.", "hidden"),
])
def test_sanitize_name(name, expected):
    got = outputs.sanitize_name(name)
    assert got == expected
    assert "/" not in got and "\\" not in got and ".." not in got and got
    assert len(outputs.sanitize_name("x" * 1000)) <= 120


def test_check_output_dir_and_plan(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        outputs.check_output_dir(tmp_path / "missing")
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(NotADirectoryError, match="not a folder"):
        outputs.check_output_dir(f)
    made = outputs.check_output_dir(tmp_path / "new" / "deep", create=True)
    assert made.is_dir()
    if os.geteuid() != 0:  # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(PermissionError, match="not writable"):
            outputs.check_output_dir(ro)
    plan = outputs.plan_outputs(made, {("lm", "Floor"): "Floor.exr", "stats": "stats.json"})
    assert plan[("lm", "Floor")] == made / "Floor.exr"
    with pytest.raises(ValueError, match="collide"):
        outputs.plan_outputs(made, {"a": "a/b.exr", "b": "A_b.exr"})
    (made / "stats.json").write_text("{}")
    (made / "Floor.exr").write_text("{}")
    with pytest.raises(FileExistsError, match="2 output file"):
        outputs.plan_outputs(made, {"lm": "Floor.exr", "stats": "stats.json"})
    assert outputs.plan_outputs(made, {"stats": "stats.json"}, overwrite=True)
    assert no_temp_files(made)


def test_store_image_datablock():
    bpy = pytest.importorskip("bpy")
    img = gradient(h=4, w=3, c=1)
    image = outputs.store_image_datablock("penumbra_test_shadow", img)
    assert tuple(image.size) == (3, 4) and image.is_float
    assert image.colorspace_settings.name == "Non-Color"
    px = np.empty(3 * 4 * 4, np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(4, 3, 4)
    np.testing.assert_allclose(px[..., 0], img[..., 0])  # same bottom-up rows
    np.testing.assert_allclose(px[..., 3], 1.0)
    assert image.packed_file is not None
    # Updating in place (new size, new values) keeps the same datablock, and
    # the pixels survive a reload (changing the colour space reloads).
    again = outputs.store_image_datablock("penumbra_test_shadow", np.full((8, 6, 3), 0.25))
    assert again == image and tuple(again.size) == (6, 8)
    again.colorspace_settings.name = "Non-Color"
    again.reload()
    assert tuple(again.size) == (6, 8) and np.allclose(again.pixels[:4], (0.25, 0.25, 0.25, 1.0))
    loose = outputs.store_image_datablock("penumbra_test_loose", np.ones((2, 2)), pack=False)
    assert loose.packed_file is None and loose.pixels[0] == 1.0
    bpy.data.images.remove(loose)
    bpy.data.images.remove(image)
