"""Shared set-up for the benchmark scripts: load the package, time things."""
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from package_loader import load_package  # noqa: E402

penumbra = load_package()

# The bpy wheel makes mathutils (the BVHTree backend) importable only after
# bpy itself; core never imports it, so the benchmarks do.
import bpy  # noqa: E402,F401


def timed(fn, repeats=1):
    """(result of the last run, median wall seconds over ``repeats`` runs)."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def penumbra_rmse(estimate, exact, lo=0.01, hi=0.99):
    """RMSE and max error over the penumbra (lo < exact < hi)."""
    import numpy as np

    m = (exact > lo) & (exact < hi)
    err = estimate[m] - exact[m]
    return float(np.sqrt(np.mean(err ** 2))), float(np.abs(err).max()), int(m.sum())
