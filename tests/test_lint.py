"""The repository keeps its lint rules (``ruff.toml``): ``ruff check`` over
the whole tree, with the ruff that requirements.txt installs (the default
Blender's environment; the other series' environments skip this test)."""
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _ruff() -> str:
    exe = pathlib.Path(sys.executable).with_name("ruff")
    found = str(exe) if exe.exists() else shutil.which("ruff")
    if not found:
        pytest.skip("ruff is not installed here (requirements.txt installs it for the default Blender)")
    return found


def test_ruff_finds_nothing():
    r = subprocess.run([_ruff(), "check", "--no-cache", "--output-format", "concise", "."],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_ruff_reports_a_violation(tmp_path):
    """The check can fail: the same configuration flags an unused import."""
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n")
    r = subprocess.run([_ruff(), "check", "--no-cache", "--config", str(ROOT / "ruff.toml"), str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "F401" in r.stdout, r.stdout + r.stderr
