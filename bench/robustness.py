"""Issue 7's robustness suite: per scene, penumbra RMSE, max error, tests per
texel, and the jittered sample count that reaches the same RMSE.

    .venv/bin/python bench/robustness.py [--quality high] [--backend embree]

Writes the Markdown table to docs/robustness.md. Scenes: tests/robustness_scenes.py.
"""
import argparse
import sys

import numpy as np

from _common import ROOT, penumbra_rmse, timed

sys.path.insert(0, str(ROOT / "tests"))
from robustness_scenes import SCENES  # noqa: E402

from penumbra.core.visibility.occluder_bounds import OccluderBounds  # noqa: E402
from penumbra.dev.reference import stratified_estimate  # noqa: E402
from penumbra.core.settings import QUALITY_PRESETS, Settings  # noqa: E402
from penumbra.core.shade import shade_light  # noqa: E402
from penumbra.core.visibility.backends import make_visibility  # noqa: E402


def _shadow_factor(r):
    u = r.unshadowed.sum(1)
    return np.where(u > 0, r.shadowed.sum(1) / np.where(u > 0, u, 1.0), 1.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quality", default="high", choices=QUALITY_PRESETS)
    ap.add_argument("--backend", default="embree", choices=("bvh", "embree"))
    args = ap.parse_args()
    rows = []
    for make in SCENES:
        sc = make()
        vis, _ = make_visibility(sc.vertices, sc.triangles, args.backend)
        ob = OccluderBounds(sc.vertices, sc.triangles)
        ref = sc.reference(vis)
        line = [sc.name, len(sc.points), "exact" if sc.convex is not None else "stratified 4096"]
        for quality in ("standard", args.quality):
            s = Settings.preset(quality)
            r, sec = timed(lambda: shade_light(sc.points, sc.normals, sc.light, vis, s, sc.query_ids, sc.prev,
                                               occluder_bounds=ob))
            rmse, emax, n_pen = penumbra_rmse(_shadow_factor(r), ref)
            # Jittered samples reaching the same penumbra RMSE (doubling search, seed != reference's).
            match = ">1024"
            for n in (1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024):
                j = stratified_estimate(sc.points, sc.normals, sc.light, vis, n, seed=1)[1]
                if penumbra_rmse(j, ref)[0] <= rmse:
                    match = str(n)
                    break
            line += [f"{rmse:.4f}", f"{np.abs(_shadow_factor(r) - ref).max():.3f}", f"{r.tests.mean():.1f}", match]
        rows.append(line)
        print(" | ".join(str(x) for x in line), flush=True)
    head = ("| scene | texels | reference | standard RMSE | standard max | standard tests | jittered n (same RMSE) "
            f"| {args.quality} RMSE | {args.quality} max | {args.quality} tests | jittered n (same RMSE) |")
    md = ["# Robustness suite (issue 7)", "",
          f"`bench/robustness.py --quality {args.quality} --backend {args.backend}`; scenes in "
          "`tests/robustness_scenes.py`. RMSE over the penumbra (0.01 < reference < 0.99), max error over all "
          "texels, shadow-factor units; tests = mean visibility tests per texel; occluder bounds on. "
          "Jittered n: smallest power of two of jittered stratified samples per texel whose penumbra RMSE "
          "is at most ours.", "", head, "|" + "---|" * 11]
    md += ["| " + " | ".join(str(x) for x in line) + " |" for line in rows]
    (ROOT / "docs").mkdir(exist_ok=True)
    (ROOT / "docs" / "robustness.md").write_text("\n".join(md) + "\n")
    print("wrote docs/robustness.md")


if __name__ == "__main__":
    main()
