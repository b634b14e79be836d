"""Run the whole test suite on several Blenders, one after the other, and
print one line per version: tests passed and seconds.

    python tools/test_matrix.py 4.2 4.5 5.0 5.2 [-- pytest arguments]

Behind ``./penumbra test --matrix {ci|all|V,V,...}``. Each version runs as
``./penumbra test --blender V`` (its own environment, ``.venv-V``, made on
first use; 5.0 is the default ``.venv``), with pytest's output streamed as
it comes, closing summary line included. The exit status is 0 only if every
version passed. Standard library only.
"""
from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
SUMMARY = re.compile(r"^=*\s*(?P<body>(?:\d+ \w+(?:, )?)+) in (?P<secs>[\d.]+)s")


def bpy_pin(version: str) -> str:
    req = ROOT / ("requirements.txt" if version == "5.0" else f"requirements/blender-{version}.txt")
    for line in req.read_text().splitlines():
        if line.startswith("bpy=="):
            return line[len("bpy=="):].strip()
    return "?"


def run_one(version: str, pytest_args: list) -> dict:
    start = time.monotonic()
    proc = subprocess.Popen([str(ROOT / "penumbra"), "test", "--blender", version, *pytest_args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    summary = None
    for line in proc.stdout:
        sys.stdout.write(line)
        sys.stdout.flush()
        m = SUMMARY.match(line.strip())
        if m:
            summary = m
    code = proc.wait()
    wall = time.monotonic() - start
    counts = dict((k, int(n)) for n, k in re.findall(r"(\d+) (\w+)", summary.group("body"))) if summary else {}
    return {"version": version, "code": code, "wall": wall, "counts": counts,
            "pytest_seconds": float(summary.group("secs")) if summary else None}


def line_for(r: dict) -> str:
    c = r["counts"]
    py = "3.13" if tuple(map(int, r["version"].split(".")[:2])) >= (5, 1) else "3.11"
    extra = ", ".join(f"{n} {k}" for k, n in c.items() if k != "passed")
    status = "OK" if r["code"] == 0 else f"FAILED (exit {r['code']})"
    tests = f"{c.get('passed', 0)} passed" + (f" ({extra})" if extra else "")
    secs = f"{r['pytest_seconds']:.0f} s in pytest" if r["pytest_seconds"] is not None else "no pytest summary"
    return (f"blender {r['version']:<4} bpy {bpy_pin(r['version']):<7} Python {py}: {tests}, "
            f"{secs}, {r['wall']:.0f} s with setup  {status}")


def main(argv: list) -> int:
    if "--" in argv:
        i = argv.index("--")
        versions, pytest_args = argv[:i], argv[i + 1:]
    else:
        versions, pytest_args = argv, []
    if not versions:
        print("usage: test_matrix.py VERSION [VERSION ...] [-- pytest arguments]", file=sys.stderr)
        return 2
    results = []
    for v in versions:
        print(f"==== Blender {v} (bpy {bpy_pin(v)}) ====", flush=True)
        results.append(run_one(v, pytest_args))
    print("\nBlender matrix (tests passed, seconds):")
    for r in results:
        print(line_for(r))
    failed = [r["version"] for r in results if r["code"] != 0]
    total = sum(r["wall"] for r in results)
    print(f"matrix: {len(results) - len(failed)} of {len(results)} Blender versions passed in {total:.0f} s"
          + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
