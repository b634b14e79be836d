"""Issue 5's figure: a 1920×1080 camera pass of the paper's Fig. 7 scene.

    .venv/bin/python bench/camera_pass.py [--width 1920 --height 1080] [--quality standard] [--backend auto]

Builds the Fig. 7 scene in bpy (``dev/demo.build_fig7_scene``: floor,
sphere, cone, box, the emissive triangle light, a camera above and in
front), bakes the camera pass (``pipeline/camera_job.CameraJob``) and
prints the wall-clock seconds (total, primary rays, shading, writing), the
pixels hit, the mean visibility tests per hit pixel and the process's peak
resident memory (the whole process, Blender included). Writes the
multilayer EXR, the configuration PNG and the stats JSON to
out/bench/camera/ (replacing earlier ones).
"""
import argparse
import json
import os
import resource
import time

import bpy  # noqa: E402

from _common import ROOT, penumbra  # noqa: F401  (loads the package)

from penumbra.core.settings import QUALITY_PRESETS  # noqa: E402
from penumbra.dev.demo import build_fig7_scene  # noqa: E402
from penumbra.pipeline.camera_job import CameraJob  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    ap.add_argument("--quality", default="standard", choices=QUALITY_PRESETS)
    ap.add_argument("--backend", default="auto", choices=("auto", "embree", "bvh"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "camera"))
    args = ap.parse_args()

    build_fig7_scene()
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = args.width, args.height, 100
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    job = CameraJob(sc, BakeRequest(camera=True, output_dir=args.out, overwrite=True, quality=args.quality,
                                    backend=args.backend, seed=args.seed))
    t_init = time.perf_counter() - t0
    out = job.run()
    total = time.perf_counter() - t0
    s = out.stats
    print(f"Fig. 7 camera pass {args.width}x{args.height}, {args.quality} settings, {s['settings']['backend']}, "
          f"seed {args.seed}")
    print(f"  pixels hit: {s['hit_pixels']} of {s['pixels']}")
    print(f"  visibility tests per hit pixel (mean): {s['tests_per_pixel_mean']:.2f}")
    print(f"  seconds: total {total:.2f} (set-up {t_init:.2f}, primary rays {s['seconds']['primary_rays']:.2f}, "
          f"shade {s['seconds']['shade']:.2f}, assemble {s['seconds']['assemble']:.2f}, "
          f"write {s['seconds']['write']:.2f})")
    print(f"  throughput {s['hit_pixels'] / s['seconds']['shade'] / 1e3:.1f} k pixels/s shaded")
    print(f"  dominant configurations: {s['dominant_configuration_pixels']}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(f"  peak resident memory: {peak_mb:.0f} MiB")
    print(f"  files: {', '.join(out.files)}")
    summary = {"width": args.width, "height": args.height, "quality": args.quality, "backend": s["settings"]["backend"],
               "seconds_wall": total, "peak_rss_mib": peak_mb, "hit_pixels": s["hit_pixels"],
               "tests_per_pixel_mean": s["tests_per_pixel_mean"],
               "seconds": s["seconds"]}
    with open(os.path.join(args.out, f"bench_{args.width}x{args.height}_{args.quality}.json"), "w") as f:
        json.dump(summary, f, indent=2)


if __name__ == "__main__":
    main()
