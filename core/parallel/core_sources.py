"""The core's own source files and a digest of them, which names one version
of the core: a Dask worker imports it under a name made from the digest, and
a parked worker process serves only pools of the same version."""
from __future__ import annotations

import hashlib
import os


def core_dir() -> str:
    """The ``core/`` folder this file is in."""
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def core_files(root: str) -> list:
    """The ``.py`` files under ``root``, in a fixed order."""
    out = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        out += [os.path.join(folder, f) for f in sorted(files) if f.endswith(".py")]
    return out


def core_digest(root: str | None = None) -> str:
    """SHA-256 (hex) of the sources' relative paths and contents."""
    root = root or core_dir()
    h = hashlib.sha256()
    for path in core_files(root):
        h.update(os.path.relpath(path, root).replace(os.sep, "/").encode())
        with open(path, "rb") as f:
            h.update(f.read())
    return h.hexdigest()
