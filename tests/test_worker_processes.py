"""Chunks baked in worker processes (``core/parallel/tasks.py``, ``core/parallel/process_pool.py``).

The answer must not depend on who bakes a chunk: the same arrays and stats
for 1 and 2 workers, through the core, a real BakeJob, the camera pass and
the Python API. A cancel kills the workers at once; a worker that dies is a
clear BakeError, not a hang; a task runs in a bare interpreter without bpy.
A finished bake parks its workers for the next one, which bakes its own
scene with them bit for bit; parked workers leave after their idle time.
"""
import os
import pickle
import platform
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from penumbra.core.parallel import process_pool, tasks
from penumbra.core.parallel.point_baker import PointBaker, PointSet, bake_points
from penumbra.core.parallel.process_pool import ProcessPool, WorkerError
from penumbra.core.settings import Settings
from penumbra.core.visibility.backends import make_visibility
from penumbra.core.visibility.occluder_bounds import OccluderBounds
from penumbra.dev.procedural_scenes import fig7_scene

pytest.importorskip("embreex")


@pytest.fixture(autouse=True)
def no_parked_workers():
    """Each test starts and ends with no workers parked by another."""
    process_pool.release_idle_workers()
    yield
    process_pool.release_idle_workers()


def _fig7_points(n, light="triangle"):
    sc = fig7_scene(light)
    verts, tris = sc.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend="embree")
    return sc, vis, OccluderBounds(verts, tris), PointSet(*sc.floor_grid(n))


def _same(a, b):
    assert np.array_equal(a.unshadowed, b.unshadowed) and np.array_equal(a.shadowed, b.shadowed)
    assert np.array_equal(a.tests, b.tests) and np.array_equal(a.config, b.config)
    assert list(a.config_counts.items()) == list(b.config_counts.items())  # order too: the stats JSON


def test_two_workers_give_the_same_bits_through_the_core():
    sc, vis, bounds, ps = _fig7_points(32)
    s = Settings.preset("standard")
    one = bake_points(ps, [sc.light], vis, s, chunk_points=96, occluder_bounds=bounds)
    two = bake_points(ps, [sc.light], vis, s, chunk_points=96, occluder_bounds=bounds, workers=2)
    _same(one, two)


def _pool_pids(pool):
    return sorted(p.pid for p in pool.processes)


def test_the_next_bake_takes_the_parked_workers_and_bakes_its_own_scene():
    """A finished pool parks its workers; the next pool (another scene:
    the square light, other occluder bounds) takes them, and its bytes are
    those of a bake in this process, not of the scene they baked before."""
    s = Settings.preset("standard")
    first = []
    for light in ("triangle", "square"):
        sc, vis, bounds, ps = _fig7_points(24, light)
        one = bake_points(ps, [sc.light], vis, s, chunk_points=96, occluder_bounds=bounds)
        payload = tasks.scene_payload(vis.vertices, vis.triangles, [sc.light], s, bounds=bounds.params)
        with process_pool.ProcessPool(2, payload) as pool:
            two = PointBaker(ps, [sc.light], vis, s, 96, bounds, pool).run()
        _same(one, two)
        assert sorted(process_pool.parked_worker_pids()) == _pool_pids(pool)
        first.append((pool.reused, _pool_pids(pool)))
    assert first[0][0] == 0 and first[1] == (2, first[0][1])
    process_pool.release_idle_workers()
    assert _children() == [] and pool.alive() == []


def test_a_pool_closed_without_parking_kills_its_workers():
    sc, vis, bounds, ps = _fig7_points(8)
    payload = tasks.scene_payload(vis.vertices, vis.triangles, [sc.light], Settings.preset("standard"))
    pool = process_pool.ProcessPool(2, payload)
    pool.submit(tasks.make_task(0, ps.points, ps.normals, ps.query_ids, ps.prev))
    pool.close()
    assert pool.alive() == [] and process_pool.parked_worker_pids() == [] and _children() == []


def test_parked_workers_leave_after_their_idle_time(monkeypatch):
    """Both workers park (one still starting when the tiny bake ends parks
    once it is ready), then leave on their own."""
    monkeypatch.setattr(process_pool, "IDLE_SECONDS", 0.5)
    sc, vis, bounds, ps = _fig7_points(8)
    bake_points(ps, [sc.light], vis, Settings.preset("standard"), chunk_points=32, workers=2)
    seen, t0 = set(), time.perf_counter()
    while time.perf_counter() - t0 < 20.0:
        now = process_pool.parked_worker_pids()
        seen |= set(now)
        if len(seen) == 2 and not now:
            break
        time.sleep(0.02)
    assert len(seen) == 2 and process_pool.parked_worker_pids() == [] and _children() == []


def test_workers_still_starting_when_a_pool_closes_park_once_ready():
    """A bake that ends before its workers have started (closed at once
    here) keeps them: each parks itself when it is ready, none is killed."""
    sc, vis, bounds, ps = _fig7_points(8)
    payload = tasks.scene_payload(vis.vertices, vis.triangles, [sc.light], Settings.preset("standard"))
    pool = process_pool.ProcessPool(2, payload)
    pids = _pool_pids(pool)
    pool.close(park=True)
    t0 = time.perf_counter()
    while len(process_pool.parked_worker_pids()) < 2 and time.perf_counter() - t0 < 30.0:
        time.sleep(0.02)
    assert sorted(process_pool.parked_worker_pids()) == pids == sorted(_children())


def test_a_parked_worker_that_died_is_replaced():
    """One parked worker dies while idle, another dies after it was handed
    out (the pool learns it only when the scene cannot be sent): the bake
    starts fresh ones and gives the same bytes."""
    s = Settings.preset("standard")
    sc, vis, bounds, ps = _fig7_points(16)
    one = bake_points(ps, [sc.light], vis, s, chunk_points=64, occluder_bounds=bounds)
    bake_points(ps, [sc.light], vis, s, chunk_points=64, occluder_bounds=bounds, workers=2)
    parked = process_pool.parked_worker_pids()
    os.kill(parked[0], signal.SIGKILL)
    time.sleep(0.2)
    take = process_pool._parked.take

    def take_then_kill(kind, n):
        got = take(kind, n)
        for p in got:
            p.kill()
            p.wait()
        return got

    process_pool._parked.take = take_then_kill
    try:
        payload = tasks.scene_payload(vis.vertices, vis.triangles, [sc.light], s, bounds=bounds.params)
        with process_pool.ProcessPool(2, payload) as pool:
            two = PointBaker(ps, [sc.light], vis, s, 64, bounds, pool).run()
    finally:
        process_pool._parked.take = take
    _same(one, two)
    assert pool.reused == 1 and not set(_pool_pids(pool)) & set(parked)


def test_a_task_runs_in_a_bare_interpreter_without_bpy(tmp_path):
    """``-I`` (no environment, no user site), no add-on package, bpy and
    mathutils made unimportable, only numpy's site-packages on the path: the
    core loads by file path and bakes a chunk, bit for bit as here."""
    import numpy

    sc, vis, bounds, ps = _fig7_points(16)
    payload = tasks.scene_payload(*sc.occluder_mesh(), [sc.light], Settings.preset("standard"),
                                  bounds=bounds.params)
    task = tasks.make_task(0, ps.points, ps.normals, ps.query_ids, ps.prev)
    expected = bake_points(ps, [sc.light], vis, Settings.preset("standard"), occluder_bounds=bounds)
    inp, out = tmp_path / "in.pickle", tmp_path / "out.pickle"
    inp.write_bytes(pickle.dumps((payload, task)))
    core = os.path.dirname(os.path.dirname(tasks.__file__))
    script = f"""
import importlib, importlib.util, pickle, sys
sys.modules["bpy"] = sys.modules["mathutils"] = None  # importing either now fails
sys.path[:] = [p for p in sys.path if "site-packages" not in p] + [{os.path.dirname(os.path.dirname(numpy.__file__))!r}]
spec = importlib.util.spec_from_file_location("_bare_core", {core!r} + "/__init__.py",
                                              submodule_search_locations=[{core!r}])
sys.modules["_bare_core"] = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sys.modules["_bare_core"])
tasks = importlib.import_module("_bare_core.parallel.tasks")
payload, task = pickle.load(open({str(inp)!r}, "rb"))
res = tasks.run_task(payload, task)
loaded = sorted(m for m, mod in sys.modules.items()
                if mod is not None and m.split(".")[0] in ("bpy", "mathutils", "penumbra"))
pickle.dump((res, loaded), open({str(out)!r}, "wb"))
"""
    subprocess.run([sys.executable, "-I", "-c", script], check=True, timeout=120)
    res, loaded = pickle.loads(out.read_bytes())
    assert loaded == []
    assert np.array_equal(res["shadowed"], expected.shadowed) and np.array_equal(res["tests"], expected.tests)
    assert np.array_equal(res["config"], expected.config)


# Blocks of 0.5 to 12 MiB, each the largest yet: with glibc's default each is
# mapped afresh (its threshold rises only once a block is freed); with the
# workers' setting they come from one heap that grows once.
_GROWING_BLOCKS = """
import resource, numpy as np
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
np.ones(1 << 17)
f0 = faults()
for k in range(1, 25):
    a = np.ones(k << 16)
    a += 1.0
    del a
print(faults() - f0)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's allocator only")
def test_workers_keep_freed_memory_for_the_next_chunk():
    """The workers' allocator setting takes effect (glibc ignores a tunable
    it does not know, silently): growing blocks fault less than half as
    often (a third, measured)."""
    def faults(env):
        run = subprocess.run([sys.executable, "-I", "-c", _GROWING_BLOCKS], env=env, capture_output=True,
                             text=True, timeout=60, check=True)
        return int(run.stdout)

    plain = {k: v for k, v in os.environ.items() if k != "GLIBC_TUNABLES"}
    assert faults(process_pool.worker_environment()) * 2 < faults(plain)


def test_a_users_allocator_tunables_win_over_the_workers(monkeypatch):
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.trim_threshold=0")
    env = process_pool.worker_environment()
    assert env["GLIBC_TUNABLES"].endswith(":glibc.malloc.trim_threshold=0")
    assert "glibc.malloc.mmap_threshold=" in env["GLIBC_TUNABLES"] and env["OMP_NUM_THREADS"] == "1"


def test_a_failing_task_is_a_clear_error():
    sc, vis, bounds, ps = _fig7_points(4)
    payload = tasks.scene_payload(*sc.occluder_mesh(), [sc.light], Settings.preset("standard"))
    with ProcessPool(1, payload) as pool:
        pool.submit(tasks.make_task(7, ps.points[:, :2], ps.normals, ps.query_ids, ps.prev))
        with pytest.raises(WorkerError, match=r"failed on chunk 7: ValueError: points must be an \(N, 3\) array"):
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < 60:
                pool.poll()
    assert pool.alive() == []


def test_only_embree_is_rebuilt_in_a_worker():
    sc = fig7_scene("triangle")
    with pytest.raises(ValueError, match="embree"):
        tasks.scene_payload(*sc.occluder_mesh(), [sc.light], Settings(), backend="bvh")


# -- through Blender: BakeJob, the camera pass, the API -----------------------

bpy = pytest.importorskip("bpy")

from penumbra import api  # noqa: E402
from penumbra.dev import demo  # noqa: E402
from penumbra.pipeline import job as bake_job  # noqa: E402
from penumbra.pipeline.camera_job import CameraJob  # noqa: E402
from penumbra.pipeline.job import Job as SteppedJob  # noqa: E402
from penumbra.pipeline.lightmap_job import BakeError, BakeJob  # noqa: E402
from penumbra.pipeline.modal_driver import ModalBakeDriver  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402


@pytest.fixture
def fig7(monkeypatch):
    demo.build_fig7_scene("triangle")
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 96, 64, 100
    # Small test bakes would otherwise stay in this process.
    monkeypatch.setattr(SteppedJob, "PROCESS_MIN_POINTS", 0)
    return sc


def _request(workers, **kw):
    return BakeRequest(**{"objects": ["Floor"], "resolution": 48, "write_images": False, "seed": 2,
                          "chunk_points": 512, "workers": workers, **kw})


def _stats(st):
    """The stats that must not depend on the workers."""
    drop = {"seconds", "seconds_total"}
    out = {k: v for k, v in st.items() if k not in drop}
    out["settings"] = {k: v for k, v in st["settings"].items() if k != "workers"}
    return out


def _children():
    """Live child processes of this one that run the worker (Linux /proc)."""
    if not os.path.isdir("/proc"):
        return []
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == os.getpid() and b"process_pool.py" in cmd:
            found.append(int(pid))
    return found


def test_two_workers_give_the_same_lightmap_and_stats(fig7):
    one_job = BakeJob(bpy.context, _request(1))
    one = one_job.run()
    two_job = BakeJob(bpy.context, _request(2))
    two = two_job.run()
    assert one_job._use_pool is False and two_job._use_pool is True and two_job.workers == 2
    assert np.array_equal(one.arrays["Floor/shadow"], two.arrays["Floor/shadow"])
    assert _stats(one.stats) == _stats(two.stats)
    # Finished: the workers are parked for the next bake, none is baking.
    assert len(process_pool.parked_worker_pids()) == 2
    assert sorted(_children()) == sorted(process_pool.parked_worker_pids())


def test_two_workers_give_the_same_camera_pass(fig7):
    one = CameraJob(bpy.context, _request(1, camera=True)).run()
    two = CameraJob(bpy.context, _request(2, camera=True)).run()
    for key in one.arrays:
        assert np.array_equal(one.arrays[key], two.arrays[key]), key
    assert _stats(one.stats) == _stats(two.stats)


def test_two_workers_through_the_api(fig7):
    out = [api.bake_lightmaps(["Floor"], settings=api.BakeSettings(resolution=40, chunk_points=400, seed=1,
                                                                   mode="irradiance", workers=w))
           for w in (1, 2)]
    assert np.array_equal(out[0].arrays["Floor/irradiance"], out[1].arrays["Floor/irradiance"])
    assert out[1].stats["settings"]["workers"] == 2
    assert _stats(out[0].stats) == _stats(out[1].stats)


def test_cancel_kills_the_workers_at_once(fig7):
    driver = ModalBakeDriver(bpy.context, _request(2, resolution=128, chunk_points=4096), budget=0.0)
    assert not driver.tick()  # the first band: the workers start and take its chunks
    pool = driver.job._pool
    assert pool is not None and len(pool.alive()) == 2
    time.sleep(1.0)  # well into the chunks
    t0 = time.perf_counter()
    driver.cancel()
    assert time.perf_counter() - t0 < 2.0
    assert pool.alive() == [] and _children() == []
    assert driver.job._pool is None


def test_a_killed_worker_stops_the_bake_with_a_clear_error(fig7):
    # Killed right after the first step has handed out work: at 256² the
    # bake is far from done (waiting instead raced a fast bake to its end).
    job = BakeJob(bpy.context, _request(2, resolution=256, chunk_points=4096))
    job.step()
    pool = job._pool
    os.kill(pool.processes[0].pid, signal.SIGKILL)
    t0 = time.perf_counter()
    with pytest.raises(BakeError, match=r"worker process \d+ was killed by signal 9 while"):
        job.run()
    assert time.perf_counter() - t0 < 10.0
    assert pool.alive() == [] and _children() == []


def test_bvh_bakes_in_this_process(fig7):
    job = BakeJob(bpy.context, _request(2, backend="bvh"))
    assert job.workers == 1 and not job._use_pool
    assert bake_job.worker_count(BakeRequest(workers=3), job.visibility) == 1


def test_two_workers_headless(fig7, tmp_path):
    """``./penumbra bake`` (tools/launch.py): the same file from 1 and 2 workers."""
    import json
    import pathlib

    from penumbra.pipeline import outputs

    blend = tmp_path / "fig7.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    launch = pathlib.Path(__file__).resolve().parents[1] / "tools" / "launch.py"
    pixels, stats = {}, {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        p = subprocess.run([sys.executable, str(launch), "bake", str(blend), "--output", str(out), "--objects", "Floor",
                            "--resolution", "128", "--quality", "draft", "--workers", str(w), "--quiet"],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        pixels[w] = outputs.read_image_file(out / "Floor_shadow.exr")[0]  # OpenImageIO or OpenEXR (Blender 4.2)
        stats[w] = json.loads((out / "Scene_stats.json").read_text())
    assert stats[2]["settings"]["workers"] == 2 and stats[1]["settings"]["workers"] == 1  # 128² is enough for processes
    assert np.array_equal(pixels[1], pixels[2])
    for st in stats.values():
        for r in st["receivers"]:
            r["files"] = [os.path.basename(f) for f in r["files"]]  # w1/ and w2/
    assert _stats(stats[1]) == _stats(stats[2])


def test_no_interpreter_to_start_bakes_here_with_a_warning(fig7, monkeypatch, tmp_path):
    from penumbra.core.parallel import process_pool

    blender = tmp_path / "blender"
    blender.write_bytes(b"")
    monkeypatch.setattr(process_pool.sys, "executable", str(blender))
    with pytest.raises(OSError, match="Blender itself"):
        process_pool.python_executable()
    out = BakeJob(bpy.context, _request(2)).run()
    assert out.stats["settings"]["workers"] == 1
    assert any("cannot start worker processes" in w for w in out.warnings)
    monkeypatch.undo()
    assert np.array_equal(out.arrays["Floor/shadow"], BakeJob(bpy.context, _request(1)).run().arrays["Floor/shadow"])
