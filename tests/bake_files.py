"""Comparing the files of two bakes of the same scene, settings and seed
(tiles and merge, Dask, the farm template): equal but for what records when
and where a bake ran."""
import json
import os
import pathlib


def same_file(a, b) -> bool:
    """The same bytes, but for the time OpenImageIO stamps into an EXR header
    (``capDate``, to the second): the file of a bake written at another time."""
    def blank(data):
        tag = b"capDate\x00string\x00\x13\x00\x00\x00"
        at = data.find(tag)
        return data if at < 0 else data[:at + len(tag)] + b"?" * 19 + data[at + len(tag) + 19:]
    return blank(pathlib.Path(a).read_bytes()) == blank(pathlib.Path(b).read_bytes())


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
