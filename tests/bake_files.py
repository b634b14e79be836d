"""Comparing the files of two bakes of the same scene, settings and seed
(tiles and merge, Dask, the farm template): the same image bytes, and stats
equal but for what records how long and where a bake ran."""
import json
import os
import pathlib


def same_file(a, b) -> bool:
    """The same bytes (image files carry no write time)."""
    return pathlib.Path(a).read_bytes() == pathlib.Path(b).read_bytes()


def stats_without_timings(path) -> dict:
    """A stats JSON without what depends on where the chunks were baked:
    timings, the worker count and the output folder."""
    st = json.loads(pathlib.Path(path).read_text())
    for k in ("seconds", "seconds_total"):
        st.pop(k)
    st["settings"].pop("workers")
    for r in st["receivers"]:
        r["files"] = [os.path.basename(f) for f in r["files"]]
    return st
