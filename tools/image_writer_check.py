"""Compare the two image writers on Penumbra's real outputs: the built-in
numpy/zlib encoder (``pipeline/image_codec.py``, what Blender 4.2 to 4.4
use) and OpenImageIO (Blender 4.5 and newer). Needs a Blender with
OpenImageIO's module (the default .venv):

    .venv/bin/python tools/image_writer_check.py [--repeat N]

For a 512² one-channel shadow lightmap (float EXR, 8-bit PNG) and a
1920x1080 camera pass (12 channels, float and half EXR) it prints each
writer's file size and write time (best of N, one thread of a shared
machine: indicative only) and checks that OpenImageIO reads the same pixels,
channel names and sample types from both files.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))


def fig7_like(h, w, c, seed=0):
    """Smooth shadow-like values with soft edges and flat regions, like a
    lightmap: mostly 1 (lit), some 0 (umbra), ramps in between."""
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    chans = []
    for k in range(c):
        d = np.hypot(x - 0.3 - 0.05 * k, y - 0.5) - 0.2
        chans.append(np.clip(d * 12.0, 0.0, 1.0))
    return np.stack(chans, axis=-1).astype(np.float32)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    import bpy  # noqa: F401

    from package_loader import load_package

    load_package()
    from penumbra.pipeline import outputs

    if outputs._oiio() is None:
        print("this Blender's Python has no OpenImageIO module: nothing to compare with", file=sys.stderr)
        return 1
    cases = [
        ("lightmap 512² shadow, float EXR", fig7_like(512, 512, 1), "exr", {"half": False}, None),
        ("lightmap 512² shadow, 8-bit PNG", fig7_like(512, 512, 1), "png", {"bit_depth": 8}, None),
        ("camera 1920x1080, 12 channels, float EXR", fig7_like(1080, 1920, 12), "exr", {"half": False},
         [f"Pass{i}.Y" for i in range(12)]),
        ("camera 1920x1080, 12 channels, half EXR", fig7_like(1080, 1920, 12), "exr", {"half": True},
         [f"Pass{i}.Y" for i in range(12)]),
    ]
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for label, px, fmt, kw, names in cases:
            row = []
            files = {}
            for writer in ("builtin", "oiio"):
                best = float("inf")
                for i in range(args.repeat):
                    path = pathlib.Path(tmp) / f"{writer}{i}-{len(px)}-{px.shape[2]}-{kw}.{fmt}"
                    t = time.perf_counter()
                    outputs.write_image_file(path, px, fmt, channel_names=names, writer=writer, **kw)
                    best = min(best, time.perf_counter() - t)
                files[writer] = path
                row.append(f"{writer} {path.stat().st_size / 1e6:.2f} MB {best * 1e3:.0f} ms")
            a = outputs.read_image_file(files["builtin"], with_formats=True)
            b = outputs.read_image_file(files["oiio"], with_formats=True)
            same = a[1:] == b[1:] and np.array_equal(a[0], b[0])
            ok &= same
            print(f"{label}: {'; '.join(row)}; same pixels: {same}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
