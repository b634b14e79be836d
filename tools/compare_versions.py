"""Bake the demo scene in several Blenders and compare the pixels with the
reference version's (5.0 by default).

    ./penumbra compare [--resolution N] [--reference V] [VERSION ...]

Each version runs ``./penumbra demo --blender V --out out/versions/V``: the
Fig. 7 scene is built from scratch by that Blender (a .blend saved by 5.0
does not open in 4.2), baked through the full pipeline, and written by that
version's image writer (OpenImageIO or the built-in one). The EXR and PNG
files are then read here by OpenEXR's and pypng's own libraries and compared
with the reference's: the largest absolute difference and the number of
texels that differ, per version. Exit status 0 when every version matches
the reference exactly (or within ``--tolerance``).
"""
from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]

def _tested_series() -> tuple:
    """The Blender series the ``penumbra`` script tests (its ALL_BLENDERS): one place for that list."""
    import re

    script = (ROOT / "penumbra").read_text()
    return tuple(re.search(r'^ALL_BLENDERS="([^"]+)"', script, re.M).group(1).split())


DEFAULT_VERSIONS = _tested_series()


def read_exr(path) -> np.ndarray:
    import OpenEXR

    chans = OpenEXR.File(str(path), separate_channels=True).channels()
    return np.stack([np.asarray(chans[n].pixels, dtype=np.float64) for n in sorted(chans)], axis=-1)


def read_png(path) -> np.ndarray:
    import png

    w, h, rows, info = png.Reader(filename=str(path)).read()
    return np.vstack([np.asarray(r, dtype=np.float64) for r in rows]).reshape(h, w, info["planes"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="penumbra compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("versions", nargs="*", default=list(DEFAULT_VERSIONS))
    ap.add_argument("--reference", default="5.0")
    ap.add_argument("--resolution", type=int, default=512, help="lightmap size (default 512, the demo's)")
    ap.add_argument("--tolerance", type=float, default=0.0, help="largest difference accepted (default 0)")
    ap.add_argument("--out", default=str(ROOT / "out" / "versions"))
    args = ap.parse_args(argv)
    versions = list(dict.fromkeys([args.reference, *args.versions]))
    results = {}
    for v in versions:
        out = pathlib.Path(args.out) / v
        print(f"==== Blender {v}: ./penumbra demo --blender {v} --out {out} --resolution {args.resolution}", flush=True)
        r = subprocess.run([str(ROOT / "penumbra"), "demo", "--blender", v, "--out", str(out),
                            "--resolution", str(args.resolution)], cwd=ROOT)
        if r.returncode != 0:
            print(f"compare: the demo failed on Blender {v} (exit {r.returncode})", file=sys.stderr)
            return 1
        results[v] = {"exr": read_exr(out / "Floor_shadow.exr"), "png": read_png(out / "Floor_shadow.png")}
    ref = results[args.reference]
    print(f"\nDemo floor lightmap ({args.resolution}², standard preset) against Blender {args.reference}:")
    worst = 0.0
    for v in versions:
        if v == args.reference:
            continue
        d = np.abs(results[v]["exr"] - ref["exr"])
        dp = np.abs(results[v]["png"] - ref["png"])
        worst = max(worst, float(d.max()))
        print(f"blender {v:<4}: EXR largest difference {d.max():.3g} ({int((d > 0).sum())} of {d.size} texels differ), "
              f"PNG largest difference {int(dp.max())}/255")
    print(f"largest difference across versions: {worst:.3g}")
    return 0 if worst <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
