"""The built-in EXR/PNG writer (pipeline/image_codec.py, used where
Blender's Python has no OpenImageIO module, e.g. 4.2): its files are read
back by independent libraries, OpenEXR's own Python binding and pypng, and,
where Blender has OpenImageIO, compared with OpenImageIO's files pixel for
pixel."""
import os

import numpy as np
import pytest

from penumbra.pipeline import image_codec, outputs

OpenEXR = pytest.importorskip("OpenEXR")
png = pytest.importorskip("png")


def scene_like(h=37, w=23, c=5, seed=1):
    """Bottom-up float32 pixels with structure (gradients) and noise, values
    beyond half's precision and range checks (up to 1e4, negative too)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    base = np.stack([(x + 2 * y) / (w + 2 * h) * (k + 1) for k in range(c)], axis=-1)
    base[..., -1] = rng.normal(0.0, 1000.0, (h, w))
    return base.astype(np.float32)


def read_exr(path):
    f = OpenEXR.File(str(path), separate_channels=True)
    return f.header(), {n: np.array(ch.pixels) for n, ch in f.channels().items()}


@pytest.mark.parametrize("half", [False, True])
def test_exr_read_by_openexr(tmp_path, half):
    px = scene_like()
    names = ["Shadow.Y", "Irradiance.R", "Depth.Z", "A", "Shadow.A light with a rather long name.Y"]
    p = outputs.write_image_file(tmp_path / "x.exr", px, "exr", channel_names=names, half=half, writer="builtin")
    header, chans = read_exr(p)
    assert list(chans) == sorted(names)  # OpenEXR's order: by name
    assert str(header["compression"]).endswith("ZIP_COMPRESSION")
    want_type = np.float16 if half else np.float32
    for i, n in enumerate(names):
        got = chans[n]
        assert got.dtype == want_type and got.shape == px.shape[:2]
        # Files run top-down; half is IEEE round-to-nearest-even.
        np.testing.assert_array_equal(got, px[::-1, :, i].astype(want_type))


def test_exr_incompressible_and_single_row(tmp_path):
    rng = np.random.default_rng(5)
    noise = rng.random((17, 64, 3), dtype=np.float32)  # too random for zlib: blocks stored raw
    p = outputs.write_image_file(tmp_path / "n.exr", noise, "exr", writer="builtin")
    _, chans = read_exr(p)
    for i, n in enumerate("RGB"):
        np.testing.assert_array_equal(chans[n], noise[::-1, :, i])
    tall = scene_like(h=300, w=40, c=2)  # 19 blocks of 16 scanlines: compressed in parallel, kept in order
    p = outputs.write_image_file(tmp_path / "tall.exr", tall, "exr", channel_names=["b", "a"], half=True,
                                 writer="builtin")
    _, chans = read_exr(p)
    np.testing.assert_array_equal(chans["b"], tall[::-1, :, 0].astype(np.float16))
    np.testing.assert_array_equal(chans["a"], tall[::-1, :, 1].astype(np.float16))
    row = np.arange(7, dtype=np.float32)[None, :]
    p = outputs.write_image_file(tmp_path / "row.exr", row, "exr", writer="builtin")
    np.testing.assert_array_equal(read_exr(p)[1]["Y"], row)


@pytest.mark.parametrize("depth", [8, 16])
@pytest.mark.parametrize("c", [1, 2, 3, 4])
def test_png_read_by_pypng(tmp_path, depth, c):
    px = np.clip(scene_like(h=9, w=11, c=c, seed=c) / 3.0, -0.2, 1.2).astype(np.float32)
    p = outputs.write_image_file(tmp_path / "x.png", px, "png", bit_depth=depth, writer="builtin")
    w, h, rows, info = png.Reader(filename=str(p)).read()
    assert (w, h, info["bitdepth"], info["planes"]) == (11, 9, depth, c)
    assert info["greyscale"] == (c < 3) and info["alpha"] == (c in (2, 4))
    got = np.vstack([np.asarray(r) for r in rows]).reshape(h, w, c)
    top = 2 ** depth - 1
    np.testing.assert_array_equal(got, np.rint(np.clip(px[::-1], 0, 1) * top))


def test_same_input_same_bytes_and_atomic(tmp_path):
    px = scene_like()
    a = outputs.write_image_file(tmp_path / "a.exr", px, "exr", writer="builtin")
    b = outputs.write_image_file(tmp_path / "b.exr", px, "exr", writer="builtin")
    assert a.read_bytes() == b.read_bytes()
    with pytest.raises(FileExistsError):
        outputs.write_image_file(a, px * 0, "exr", writer="builtin")
    assert a.read_bytes() == b.read_bytes()
    outputs.write_image_file(a, px * 0, "exr", writer="builtin", overwrite=True)
    assert not read_exr(a)[1]["channel0"].any()
    assert sorted(os.listdir(tmp_path)) == ["a.exr", "b.exr"]  # no temporary files left
    with pytest.raises(ValueError, match="writer"):
        outputs.write_image_file(tmp_path / "c.exr", px, "exr", writer="pillow")


def test_same_pixels_as_openimageio(tmp_path):
    pytest.importorskip("bpy")
    if outputs._oiio() is None:
        pytest.skip("this Blender's Python has no OpenImageIO module")
    px = scene_like(c=4)
    names = ["Shadow.Y", "Tests.Y", "Normal.X", "Light two.Y"]
    for kw in ({"fmt": "exr", "half": False}, {"fmt": "exr", "half": True},
               {"fmt": "png", "bit_depth": 8}, {"fmt": "png", "bit_depth": 16}):
        ext = kw["fmt"]
        chans = names if ext == "exr" else None
        src = px if ext == "exr" else np.clip(px / 3.0, 0, 1)
        mine = outputs.write_image_file(tmp_path / f"b{len(os.listdir(tmp_path))}.{ext}", src, channel_names=chans,
                                        writer="builtin", **kw)
        theirs = outputs.write_image_file(tmp_path / f"o{len(os.listdir(tmp_path))}.{ext}", src, channel_names=chans,
                                          writer="oiio", **kw)
        a, an, ak = outputs.read_image_file(mine, with_formats=True)  # read by OpenImageIO
        b, bn, bk = outputs.read_image_file(theirs, with_formats=True)
        assert (an, ak) == (bn, bk), kw
        np.testing.assert_array_equal(a, b, err_msg=str(kw))


def test_encoder_refuses_bad_samples():
    with pytest.raises(ValueError, match="uint8 or uint16"):
        image_codec.encode_png(np.zeros((2, 2, 1), np.float32))
    with pytest.raises(ValueError, match="channel names"):
        image_codec.encode_exr(np.zeros((2, 2, 2), np.float32), ["Y"])


@pytest.mark.parametrize("writer", ["builtin", "oiio"])
def test_png_alpha_channel_is_stored_as_data(tmp_path, writer):
    """A 4-channel PNG (e.g. a shadow mask of four lights) keeps each value
    as given: the colour is not divided by the 4th channel."""
    if writer == "oiio":
        pytest.importorskip("bpy")
        if outputs._oiio() is None:
            pytest.skip("this Blender's Python has no OpenImageIO module")
    px = np.array([[[0.4, 0.2, 0.1, 0.5], [1.0, 0.0, 0.3, 0.0]]], np.float32)
    p = outputs.write_image_file(tmp_path / "m.png", px, "png", bit_depth=8, writer=writer)
    _, _, rows, _ = png.Reader(filename=str(p)).read()
    assert [list(r) for r in rows] == [[102, 51, 26, 128, 255, 0, 76, 0]]
    np.testing.assert_allclose(outputs.read_image_file(p)[0], np.rint(px * 255) / 255, atol=1e-6)
