"""Mutation testing of the paper's finders and configurations (not in CI).

    /work/main/.venv/bin/python -m pip install --target ../mutlib cosmic-ray   # once, outside requirements.txt
    .venv/bin/python bench/mutation.py [--files core/finders/minimum_finding.py ...] [--mutlib ../mutlib]

For each file, cosmic-ray makes every single-operator mutant (a comparison
flipped, a constant changed, an operator swapped, a branch removed ...) and
runs the fast core tests on it; a mutant the tests do not fail "survives".
The work runs in a scratch copy of the repository (cosmic-ray edits files in
place), one mutant at a time (CPU is shared). Writes the score and every
survivor (line, operator, diff) to docs/mutation.md; the hand-written
section after the ``<!-- notes -->`` marker (which survivors are equivalent
mutants and why) is kept across runs.

Default files: the three the paper's correctness hangs on most
(minimum_finding.py, tdf.py, configurations.py); any core/ file can be named
with --files, and ``--all-core`` takes every module of core/ (``__init__``
files aside). Each file's mutants run the fast core tests plus the tests of
that file's own subject (``SUBJECT_TESTS``: the visibility backends'
tests for core/visibility/, the worker tests for core/parallel/ ...), its
own tests first so a killed mutant stops early; the sources' files also run
the robustness suite, last (``LAST_TESTS``). ``--per-file N`` keeps a
fixed random N mutants of each file (the same ones every run), so all of
core/ fits a time box; each file's score is then an estimate from N
mutants (binomial standard error up to 0.5 / sqrt(N)).

    .venv/bin/python bench/mutation.py --all-core --per-file 20 --mutlib ../mutlib
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_FILES = ["core/finders/minimum_finding.py", "core/finders/tdf.py", "core/sources/configurations.py"]
# The paper-algorithm tests first: they kill most mutants, and -x stops there.
# tests/test_mutation_gaps.py: the tests earlier runs' survivors asked for, over several files (2 s).
FAST_TESTS = ["tests/test_paper_algorithm.py", "tests/test_minimum_finding.py", "tests/test_finders.py",
              "tests/test_triangle_source.py", "tests/test_polygon_source.py", "tests/test_mutation_gaps.py"]
# The tests whose subject is a file (first), beside FAST_TESTS; a file not
# listed gets FAST_TESTS only.
SUBJECT_TESTS = {
    # The light model's colour gradients, spread and pictures show only in the lights that have them.
    "core/light.py": ["tests/test_shade.py", "tests/test_textured_lights.py", "tests/test_cycles_textured_emission.py",
                      "tests/test_emission_texture.py", "tests/test_bad_input.py"],
    "core/rng.py": ["tests/test_rng.py", "tests/test_reference.py", "tests/test_cubature.py"],
    "core/vec3.py": ["tests/test_vec3.py"],
    "core/soft_lights.py": ["tests/test_soft_lights.py", "tests/test_lamp_repair.py"],
    "core/emission_texture.py": ["tests/test_emission_texture.py"],
    "core/atlas_layout.py": ["tests/test_atlas_layout.py"],
    "core/points/seams.py": ["tests/test_seams.py"],
    "core/settings.py": ["tests/test_settings_presets.py"],
    "core/shade.py": ["tests/test_shade.py", "tests/test_textured_lights.py", "tests/test_cycles_textured_emission.py",
                      "tests/test_soft_lights.py", "tests/test_emission_texture.py"],
    "core/sources/subdivision.py": ["tests/test_subdivision_kernels.py", "tests/test_subdivision.py"],
    "core/sources/outline_refinement.py": ["tests/test_outline_refinement.py"],
    # domain_emission_mean's weights and splits only show with emission that varies: textured and lamp lights.
    "core/integrate/cubature.py": ["tests/test_cubature.py", "tests/test_textured_lights.py",
                                   "tests/test_emission_texture.py", "tests/test_soft_lights.py"],
    "core/integrate/lambert.py": ["tests/test_lambert.py", "tests/test_cubature.py"],
    "core/visibility/backends.py": ["tests/test_bvh_visibility.py"],
    "core/visibility/bvh.py": ["tests/test_bvh_visibility.py"],
    "core/visibility/embree.py": ["tests/test_bvh_visibility.py"],
    "core/visibility/interface.py": ["tests/test_bvh_visibility.py", "tests/test_reference.py"],
    "core/visibility/occluder_bounds.py": ["tests/test_occluder_bounds.py"],
    "core/points/raster.py": ["tests/test_raster.py"],
    "core/points/camera_rays.py": ["tests/test_camera_rays.py"],
    "core/parallel/point_baker.py": ["tests/test_batches.py", "tests/test_worker_processes.py"],
    "core/parallel/batches.py": ["tests/test_batches.py"],
    "core/parallel/core_sources.py": ["tests/test_worker_processes.py", "tests/test_dask_pool.py"],
    "core/parallel/process_pool.py": ["tests/test_worker_processes.py"],
    "core/parallel/dask_pool.py": ["tests/test_dask_pool.py"],
    "core/parallel/tasks.py": ["tests/test_worker_processes.py", "tests/test_subdivision.py"],
}
# Slow subject tests, run last (after FAST_TESTS, so a mutant they would
# not be needed for fails early): the robustness suite's repairs (fence,
# blind spot, louvre) and its pinned tests per texel, which also catch a
# change of random stream (about 30 s).
LAST_TESTS = {path: ["tests/test_robustness.py"] for path in (
    "core/sources/subdivision.py", "core/sources/triangle_source.py", "core/sources/polygon_source.py",
    "core/sources/outline_refinement.py")}
NOTES = "<!-- notes -->"


def core_files():
    """Every module of core/ but the package ``__init__`` files, sorted."""
    out = []
    for d, _, names in os.walk(os.path.join(ROOT, "core")):
        for n in names:
            if n.endswith(".py") and n != "__init__.py":
                out.append(os.path.relpath(os.path.join(d, n), ROOT).replace(os.sep, "/"))
    return sorted(out)


def tests_for(path):
    own = SUBJECT_TESTS.get(path, [])
    return own + [t for t in FAST_TESTS if t not in own] + LAST_TESTS.get(path, [])


def _copy_repo(dst):
    def ignore(d, names):
        return [n for n in names if n in (".git", "__pycache__", "out", ".pytest_cache", "mutants")]
    shutil.copytree(ROOT, dst, symlinks=True, ignore=ignore)


def _run(cmd, cwd, env):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        sys.stderr.write(r.stdout + r.stderr)
        raise SystemExit(f"failed: {' '.join(cmd)}")
    return r.stdout


def _sample(db, fraction, seed=0, count=None):
    """Keep a fixed random ``fraction`` (or ``count``) of the mutants (same
    ones every run: drawn with ``seed`` over the mutants in source order), so
    a long file fits the time box; the score is then an estimate."""
    import random
    import sqlite3
    con = sqlite3.connect(db)
    rows = con.execute("select job_id from mutation_specs order by start_pos_row, start_pos_col, "
                       "operator_name, occurrence").fetchall()
    rnd = random.Random(seed)
    if count is not None:
        keep = set(rnd.sample(range(len(rows)), min(count, len(rows))))
        drop = [r[0] for i, r in enumerate(rows) if i not in keep]
    else:
        drop = [r[0] for r in rows if rnd.random() >= fraction]
    con.executemany("delete from mutation_specs where job_id = ?", [(j,) for j in drop])
    con.executemany("delete from work_items where job_id = ?", [(j,) for j in drop])
    con.commit()
    con.close()
    return len(rows)


def mutate_file(path, work, env, timeout, python, fraction=1.0, count=None):
    name = os.path.basename(path).replace(".py", "")
    cfg = os.path.join(work, f"cr_{name}.toml")
    db = os.path.join(work, f"cr_{name}.sqlite")
    tests = " ".join(tests_for(path))
    with open(cfg, "w") as f:
        f.write(f"""[cosmic-ray]
module-path = "{path}"
timeout = {timeout}
excluded-modules = []
test-command = "{python} -m pytest -x -q -p no:cacheprovider {tests}"

[cosmic-ray.distributor]
name = "local"
""")
    cr = [python, "-m", "cosmic_ray.cli"]
    _run(cr + ["init", cfg, db], work, env)
    made = _sample(db, fraction, count=count) if (fraction < 1.0 or count is not None) else None
    _run(cr + ["baseline", cfg], work, env)
    t0 = time.time()
    _run(cr + ["exec", cfg, db], work, env)
    seconds = time.time() - t0
    rows = []
    for line in _run(cr + ["dump", db], work, env).splitlines():
        item, result = json.loads(line)
        rows.append((item, result))
    return rows, seconds, made


def summarise(path, rows):
    killed, survived, other = 0, [], 0
    for item, result in rows:
        if not result:
            other += 1
            continue
        outcome = result.get("test_outcome")
        if result.get("worker_outcome") != "normal":
            other += 1  # timeouts count as killed by cosmic-ray's convention; reported apart
            if result.get("worker_outcome") == "timeout":
                killed += 1
            continue
        if outcome == "survived":
            mut = item["mutations"][0]
            survived.append((mut["start_pos"][0], mut["operator_name"], result.get("diff", "")))
        elif outcome == "killed":
            killed += 1
        else:
            other += 1
    total = killed + len(survived)
    return {"file": path, "mutants": len(rows), "killed": killed, "survived": survived,
            "score": killed / total if total else 1.0, "other": other}


def write_report(out, summaries, seconds):
    notes = ""
    if os.path.exists(out):
        text = open(out).read()
        if NOTES in text:
            notes = text[text.index(NOTES):]
    lines = ["# Mutation testing", "",
             "Generated by `bench/mutation.py` (cosmic-ray, one mutant at a time, the fast core tests: "
             + ", ".join(f"`{t}`" for t in FAST_TESTS) + ", after each file's own tests, `SUBJECT_TESTS` in the "
             "script, and before `LAST_TESTS`). Score = killed / (killed + survived).", "",
             "| file | mutants run (of all) | killed | survived | score |", "|---|---|---|---|---|"]
    for s in summaries:
        of = f" (of {s['made']}, sampled)" if s.get("made") else ""
        lines.append(f"| `{s['file']}` | {s['mutants']}{of} | {s['killed']} | {len(s['survived'])} "
                     f"| {s['score']:.3f} |")
    lines += ["", f"Run time {seconds / 60:.1f} min.", ""]
    for s in summaries:
        if not s["survived"]:
            continue
        lines += [f"## Survivors in `{s['file']}`", ""]
        for line, op, diff in sorted(s["survived"]):
            body = "\n".join(l for l in diff.splitlines()
                              if l.startswith(("+", "-")) and not l.startswith(("+++", "---")))
            lines += [f"- line {line}, `{op}`", "", "  ```diff", *("  " + l for l in body.splitlines()), "  ```", ""]
    text = "\n".join(lines) + "\n"
    if notes:
        text += "\n" + notes
    else:
        text += f"\n{NOTES}\n## Notes (hand-written, kept across runs)\n\n"
    with open(out, "w") as f:
        f.write(text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--files", nargs="+", default=DEFAULT_FILES)
    ap.add_argument("--all-core", action="store_true", help="every module of core/ (overrides --files)")
    ap.add_argument("--per-file", type=int, default=None, metavar="N",
                    help="run a fixed random N mutants of each file (overrides --sample)")
    ap.add_argument("--mutlib", default=os.path.join(os.path.dirname(ROOT), "mutlib"),
                    help="folder cosmic-ray was pip-installed into with --target")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per mutant's test run")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "mutation.md"))
    ap.add_argument("--keep", action="store_true", help="keep the scratch copy (printed)")
    ap.add_argument("--sample", nargs="*", default=[], metavar="FILE=FRACTION",
                    help="run only a fixed random fraction of a file's mutants, "
                         "e.g. core/finders/minimum_finding.py=0.3")
    args = ap.parse_args(argv)
    python = os.path.join(ROOT, ".venv", "bin", "python")
    env = dict(os.environ, PYTHONPATH=os.path.abspath(args.mutlib))
    work = tempfile.mkdtemp(prefix="penumbra_mut_")
    try:
        _copy_repo(os.path.join(work, "repo"))
        repo = os.path.join(work, "repo")
        summaries, total = [], 0.0
        fractions = dict((k, float(v)) for k, v in (x.split("=") for x in args.sample))
        files = core_files() if args.all_core else args.files
        for path in files:
            rows, sec, made = mutate_file(path, repo, env, args.timeout, python, fractions.get(path, 1.0),
                                          args.per_file)
            total += sec
            s = summarise(path, rows)
            s["made"] = made
            summaries.append(s)
            print(f"{path}: {s['mutants']} mutants, killed {s['killed']}, survived {len(s['survived'])}, "
                  f"score {s['score']:.3f} ({sec / 60:.1f} min)", flush=True)
            write_report(args.out, summaries, total)  # after every file: a stopped run keeps what it did
    finally:
        if args.keep:
            print("scratch copy:", work)
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
