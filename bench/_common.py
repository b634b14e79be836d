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


def _marks(name):
    return f"<!-- section:{name} -->", f"<!-- /section:{name} -->"


def kept_sections(path, skip=()):
    """The marked sections (``write_doc_section``) of the page at ``path``, as
    lines, so a script that rewrites the whole page can keep other scripts'."""
    import re

    if not path.exists():
        return []
    text = path.read_text()
    blocks = re.findall(r"<!-- section:(\S+) -->.*?<!-- /section:\1 -->", text, flags=re.S)
    out = []
    for name in blocks:
        if name in skip:
            continue
        a, b = _marks(name)
        out += text[text.index(a):text.index(b) + len(b)].split("\n") + [""]
    return out


def write_doc_section(path, name, lines):
    """Replace (or append) the marked section ``name`` of the page at ``path``."""
    a, b = _marks(name)
    block = "\n".join([a, *lines, b])
    text = path.read_text() if path.exists() else ""
    if a in text and b in text:
        text = text[:text.index(a)] + block + text[text.index(b) + len(b):]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text)


def commit_of_code():
    """The commit measured (``-dirty``: code outside docs/ changed since)."""
    import subprocess

    try:
        r = lambda *a: subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True,  # noqa: E731
                                      check=True).stdout.strip()
        dirty = r("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)docs")
        return r("rev-parse", "--short=12", "HEAD") + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def write_benchmark_section(name, title, lines):
    """Lines a script printed, as its own marked section of docs/benchmark.md
    under ``title``, stamped with the command, the date and the commit."""
    import datetime
    import shlex

    command = " ".join([".venv/bin/python", *map(shlex.quote, sys.argv)])
    stamp = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    write_doc_section(ROOT / "docs" / "benchmark.md", name,
                      [f"## {title}", "", f"Run by `{command}` on {stamp} at commit `{commit_of_code()}`:", "",
                       "```", *lines, "```"])


def fig7_floor(n: int, quality: str = "standard"):
    """The Fig. 7 floor at n x n as the bake loop takes it (triangle light,
    Embree, occluder bounds): (scene, visibility, bounds, PointSet, Settings)."""
    from penumbra.core.parallel.point_baker import PointSet
    from penumbra.core.settings import Settings
    from penumbra.core.visibility.backends import make_visibility
    from penumbra.core.visibility.occluder_bounds import OccluderBounds
    from penumbra.dev.procedural_scenes import fig7_scene

    scene = fig7_scene("triangle")
    verts, tris = scene.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend="embree")
    return scene, vis, OccluderBounds(verts, tris), PointSet(*scene.floor_grid(n)), Settings.preset(quality)
