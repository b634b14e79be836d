"""The robustness suite: per scene, penumbra RMSE, max texel error, tests per
texel, and the jittered sample counts that reach the same RMSE and the same
max error.

    .venv/bin/python bench/robustness.py [--quality high] [--backend embree] [--held-out-only]

Writes the Markdown tables to docs/robustness.md (with the commit the
figures come from). Scenes: tests/robustness_scenes.py (``SCENES``, then the
held-out ``HELD_OUT``); the light is in the occluder set in every scene.
"""
import argparse
import subprocess
import sys

import numpy as np
from _common import ROOT, penumbra_rmse, timed

sys.path.insert(0, str(ROOT / "tests"))
from robustness_scenes import HELD_OUT, SCENES  # noqa: E402

from penumbra.core.settings import QUALITY_PRESETS, Settings  # noqa: E402
from penumbra.core.shade import shade_light  # noqa: E402
from penumbra.core.visibility.backends import make_visibility  # noqa: E402
from penumbra.core.visibility.occluder_bounds import OccluderBounds  # noqa: E402
from penumbra.dev.reference import stratified_estimate  # noqa: E402

JITTER_COUNTS = tuple(2 ** k for k in range(13))  # 1 .. 4096 jittered samples per texel


def _shadow_factor(r):
    u = r.unshadowed.sum(1)
    return np.where(u > 0, r.shadowed.sum(1) / np.where(u > 0, u, 1.0), 1.0)


def jittered_match(sc, vis, ref, rmse, emax):
    """The mean tests per texel of the first jittered estimate (requests
    JITTER_COUNTS in turn; seed 1, not the reference's) whose penumbra RMSE
    is <= ``rmse``, and of the first whose max texel error is <= ``emax``
    ('>N' with N the most tests tried when none). Tests, not requests: the
    estimator draws a g x g grid per fan triangle and tests no sample below
    the horizon."""
    t_rmse = t_max = None
    tried = 0.0
    for n in JITTER_COUNTS:
        _, j, t = stratified_estimate(sc.points, sc.normals, sc.light, vis, n, seed=1)
        tried = float(t.mean())
        if t_rmse is None and penumbra_rmse(j, ref)[0] <= rmse:
            t_rmse = tried
        if t_max is None and np.abs(j - ref).max() <= emax:
            t_max = tried
        if t_rmse is not None and t_max is not None:
            break
    fmt = lambda t: f"{t:.0f}" if t is not None else f">{tried:.0f}"  # noqa: E731
    return fmt(t_rmse), fmt(t_max)


def _commit():
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "core", "tests/robustness_scenes.py"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return out.stdout.strip() + (" (with uncommitted changes)" if dirty else "")
    except OSError:
        return "unknown"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quality", default="high", choices=QUALITY_PRESETS)
    ap.add_argument("--backend", default="embree", choices=("bvh", "embree"))
    ap.add_argument("--held-out-only", action="store_true")
    args = ap.parse_args()
    tables = {}
    groups = (("held out", HELD_OUT),) if args.held_out_only else (("suite", SCENES), ("held out", HELD_OUT))
    for group, makers in groups:
        rows = []
        for make in makers:
            sc = make()
            vis, _ = make_visibility(sc.vertices, sc.triangles, args.backend)
            ob = OccluderBounds(sc.vertices, sc.triangles)
            ref = sc.reference(vis)
            line = [sc.name, len(sc.points), "exact" if sc.convex is not None else "stratified 4096"]
            for quality in ("standard", args.quality):
                s = Settings.preset(quality)
                r, sec = timed(lambda sc=sc, vis=vis, s=s, ob=ob: shade_light(
                    sc.points, sc.normals, sc.light, vis, s, sc.query_ids, sc.prev, occluder_bounds=ob))
                sf = _shadow_factor(r)
                rmse = penumbra_rmse(sf, ref)[0]
                emax = float(np.abs(sf - ref).max())
                n_rmse, n_max = jittered_match(sc, vis, ref, rmse, emax)
                line += [f"{rmse:.4f}", f"{emax:.3f}", f"{r.tests.mean():.1f}", n_rmse, n_max]
            rows.append(line)
            print(group, "|", " | ".join(str(x) for x in line), flush=True)
        tables[group] = rows
    q = args.quality
    head = ("| scene | texels | reference | standard RMSE | standard max | standard tests | jittered tests, same RMSE "
            f"| jittered tests, same max | {q} RMSE | {q} max | {q} tests | jittered tests, same RMSE "
            "| jittered tests, same max |")
    md = ["# Robustness suite", "",
          f"`.venv/bin/python bench/robustness.py --quality {q} --backend {args.backend}`, measured at commit "
          f"{_commit()}; scenes in `tests/robustness_scenes.py`. Every scene's light is in the occluder set (a "
          "glowing mesh casts shadows at Blender's defaults). RMSE over the penumbra (0.01 < reference < 0.99), "
          "max error over all texels, shadow-factor units; tests = mean visibility tests per texel; occluder "
          "bounds on. Jittered tests: the mean visibility tests per texel of the first jittered stratified "
          "estimate (1, 2, 4, ... 4096 samples requested; seed 1, not the reference's) whose penumbra RMSE, or "
          "max texel error, is at most ours: what jittered sampling pays for the same error. Where the reference "
          "is itself stratified (4096 samples), errors near its own noise cannot be matched.", ""]
    titles = {"suite": "## The suite (scenes built while the repairs were designed)",
              "held out": "## Held-out scenes (built afterwards; glowing meshes at Blender's defaults)"}
    for group, rows in tables.items():
        md += [titles[group], "", head, "|" + "---|" * 13]
        md += ["| " + " | ".join(str(x) for x in line) + " |" for line in rows]
        md.append("")
    (ROOT / "docs").mkdir(exist_ok=True)
    out = ROOT / "docs" / "robustness.md"
    notes = ""
    if out.exists() and "<!-- notes -->" in out.read_text():
        text = out.read_text()
        notes = text[text.index("<!-- notes -->"):]
    out.write_text("\n".join(md) + ("\n" + notes if notes else ""))
    print("wrote docs/robustness.md")


if __name__ == "__main__":
    main()
