"""The paper's Fig. 7 made again, beside what the paper says of it.

    .venv/bin/python bench/fig7_picture.py [--n 256] [--backend embree]

Fig. 7 of Ouellette & Fiume shows (a) the three objects lit by a triangular
source with the paper's algorithm (RSB ε = 0.05, TDF ν = 0.25, MF µ = 0.333,
26.2 visibility tests per pixel) and (b) the same scene super-sampled with
28 samples per pixel, where "slight banding is noticeable in the penumbra
of all objects, especially in the shadow cast by the sphere and by the tip
of the cone" (Section 5). The paper's images are not in our copy of it
(text only, /work/shared/seed/), so the picture sets our bakes side by side
in the figure's layout, under the paper's own captions: the ``paper``
preset (the paper's algorithm and nothing else), regular-grid
super-sampling with 28 samples (the paper's (b)), regular grid and jittered
sampling at the ``paper`` preset's own tests per texel, and the exact
answer; below each, its error against the exact reference.

Writes docs/fig7_beside_paper.png and the figures table docs/fig7.md
(tests per texel, penumbra RMSE, max error, and the Laplacian RMSE of the
error, a smoothness figure: noise and banding raise it, a smooth bias does
not). The exact reference is cached in out/bench/cache/ (shared with
bench/core_fig7.py).
"""
import argparse

import numpy as np
import plots
from _common import ROOT, timed
from cycles_compare import HI, LO, score

from penumbra.core.parallel.point_baker import PointSet, bake_points
from penumbra.core.settings import Settings
from penumbra.core.visibility.backends import make_visibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.procedural_scenes import fig7_scene
from penumbra.dev.reference import exact_shadow_factor, stratified_estimate

PAPER_TESTS = 26.2  # Fig. 7(a)'s visibility tests per pixel
PAPER_SUPERSAMPLES = 28  # Fig. 7(b)'s samples per pixel
ERROR_LIMIT = 0.05  # the error panels saturate here (shadow-factor units)


def _crop(ref, margin=6):
    """Rows and columns of the penumbra's bounding box (plus a margin)."""
    m = (ref > LO) & (ref < HI)
    r, c = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    n = ref.shape[0]
    return (slice(max(r[0] - margin, 0), min(r[-1] + margin + 1, n)),
            slice(max(c[0] - margin, 0), min(c[-1] + margin + 1, n)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--backend", default="embree", choices=("bvh", "embree"))
    args = ap.parse_args()
    n = args.n
    scene = fig7_scene("triangle")
    pts, nrm, qid, prev = scene.floor_grid(n)
    verts, tris = scene.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend=args.backend)
    cache = ROOT / "out" / "bench" / "cache" / f"fig7_triangle_{n}_exact_centres.npy"
    if cache.exists():
        exact = np.load(cache)
    else:
        exact = exact_shadow_factor(pts, nrm, scene.light, scene.occluder_vertices)
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.save(cache, exact)
    settings = Settings.preset("paper")
    res, sec = timed(lambda: bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis, settings,
                                         occluder_bounds=OccluderBounds(verts, tris)))
    ours = res.shadow_factor()
    ours_tests = float(res.tests.mean())
    matched = int(round(ours_tests))
    std, std_sec = timed(lambda: bake_points(PointSet(pts, nrm, qid, prev), [scene.light], vis,
                                             Settings.preset("standard"), occluder_bounds=OccluderBounds(verts, tris)))
    methods = [("(a) paper preset", ours, ours_tests),
               ("standard preset (default)", std.shadow_factor(), float(std.tests.mean()))]
    short = ["(a) paper", "standard", f"(b) grid {PAPER_SUPERSAMPLES}", f"grid {matched}", f"jittered {matched}"]
    for label, samples, jitter in ((f"(b) regular grid, {PAPER_SUPERSAMPLES} requested", PAPER_SUPERSAMPLES, False),
                                   (f"regular grid, {matched} requested", matched, False),
                                   (f"jittered, {matched} requested", matched, True)):
        _, sf, t = stratified_estimate(pts, nrm, scene.light, vis, samples, seed=1, jitter=jitter)
        methods.append((label, sf, float(t.mean())))
    ref_img = exact.reshape(n, n)
    known = np.ones((n, n), bool)
    rows_md = []
    for label, sf, t in methods:
        s = score(sf.reshape(n, n), ref_img, known)
        rows_md.append(f"| {label} | {t:.1f} | {s['rmse']:.5f} | {s['max_error']:.4f} | {s['laplacian_rmse']:.5f} |")
        print(f"{label:28s} tests {t:6.1f}  RMSE {s['rmse']:.5f}  max {s['max_error']:.4f}  "
              f"Laplacian RMSE {s['laplacian_rmse']:.5f}", flush=True)
    rs, cs = _crop(ref_img)
    scale = max(1, int(np.ceil(160 / (cs.stop - cs.start))))  # panels at least 160 pixels wide
    top = [plots.gray_panel(sf.reshape(n, n)[rs, cs], scale) for _, sf, _ in methods]
    top.append(plots.gray_panel(ref_img[rs, cs], scale))
    err = [plots.diverging_panel((sf.reshape(n, n) - ref_img)[rs, cs], ERROR_LIMIT, scale) for _, sf, _ in methods]
    err.append(None)
    titles = short + ["exact"]
    img = plots.panel_grid([top, err], titles, ["shadow", f"error +/-{ERROR_LIMIT}"],
                           f"Fig. 7 again: triangle light, floor {n}x{n}, penumbra crop")
    out_png = ROOT / "docs" / "fig7_beside_paper.png"
    plots.save_png(str(out_png), img)
    md = ["# Fig. 7 beside the paper", "",
          f"`.venv/bin/python bench/fig7_picture.py --n {n} --backend {args.backend}`. Scene: "
          "`dev/procedural_scenes.fig7_scene('triangle')` (sphere, cone and box; the triangular source parallel to "
          "the floor, above and slightly behind them), floor texel centres, shadow factor against the exact "
          "reference (`dev/reference.exact_shadow_factor`).", "",
          "The paper's captions (Section 5, Fig. 7): *(a) RSB (ε = 0.05), TDF (ν = 0.25), and MF (µ = 0.333), "
          f"with {PAPER_TESTS} visibility tests*; *(b) Super sampling with {PAPER_SUPERSAMPLES} samples* -- \"slight "
          "banding is noticeable in the penumbra of all objects, especially in the shadow cast by the sphere and by "
          "the tip of the cone\". Our copy of the paper is its text only, so its images cannot be shown; the picture "
          "puts our bakes in the figure's layout: (a) is the `paper` preset (the paper's algorithm, no repairs), then "
          "the `standard` preset (the default: the repairs, and RSB's ε at 0.01), (b) regular-grid "
          "super-sampling with 28 samples requested (cell centres, the paper's baseline; the fan triangle takes a "
          "g x g grid, so 5 x 5 = 25 are drawn), then regular grid and jittered sampling at (a)'s own tests per "
          "texel, and the exact answer. Bottom row: error against the "
          f"exact reference, blue below, red above, saturating at ±{ERROR_LIMIT}.", "",
          "![Fig. 7 again](fig7_beside_paper.png)", "",
          "| method | tests / texel | penumbra RMSE | max error | Laplacian RMSE (smoothness) |",
          "|---|---|---|---|---|",
          *rows_md, "",
          f"Penumbra: {LO} < exact < {HI}. Laplacian RMSE: RMSE of the 5-point Laplacian of the error image over "
          "the penumbra (noise and banding raise it, a smooth bias does not). `paper` preset bake: "
          f"{sec:.1f} s wall, `standard` {std_sec:.1f} s, on a shared 2-core machine (embree backend, exact frustum "
          "culling on: a point whose frusta meet no occluder costs only its light-vertex rays, which is why (a) spends "
          f"fewer tests than the paper's {PAPER_TESTS}).", "",
          "What the picture shows: (a)'s red is light the paper's algorithm lets through: where an occluder "
          "crosses a light edge over less than ν of it, Voronoi Search may step over the gap (Section 2.2; the "
          "speckles in the sphere's outer penumbra), and where a sharp silhouette corner reaches into the light "
          "between two edge crossings (the cone's tip and the box's corners, C011: one light vertex hidden), the "
          "chords and a single Minimum Finding point (µ = 0.333) cut the corner off (the solid red wedges). The "
          "standard preset's outline refinement, validation and subdivision remove most of it. "
          "The regular grid bands (the concentric rings the paper describes in its (b)), "
          "jittered sampling is noisy at equal tests; the Laplacian RMSE ranks that noise and banding.", ""]
    (ROOT / "docs" / "fig7.md").write_text("\n".join(md))
    print("wrote", out_png, "and docs/fig7.md")


if __name__ == "__main__":
    main()
