"""Chunks baked on a real Dask cluster (``core/parallel/dask_pool.py``).

A ``dask scheduler`` and two ``dask worker`` processes are started on
localhost for this module (bounded in time, killed at the end). The answer
must be the bytes of a local bake, also when a worker is killed half-way;
a scheduler that cannot be reached is a clear error raised while
connecting; the workers never load bpy or the add-on.
"""
import dataclasses
import json
import os
import pathlib
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from bake_files import same_file, stats_without_timings

pytest.importorskip("embreex")
distributed = pytest.importorskip("distributed")

from penumbra.core.parallel import dask_pool  # noqa: E402
from penumbra.core.parallel.dask_pool import DaskPool, DaskUnavailable, parse_address  # noqa: E402
from penumbra.core.parallel.point_baker import PointBaker, PointSet, bake_points, scene_payload_for  # noqa: E402
from penumbra.core.parallel.process_pool import WorkerError  # noqa: E402
from penumbra.core.settings import Settings  # noqa: E402
from penumbra.core.visibility.backends import make_visibility  # noqa: E402
from penumbra.core.visibility.occluder_bounds import OccluderBounds  # noqa: E402
from penumbra.dev.procedural_scenes import fig7_scene  # noqa: E402

START_TIMEOUT = 90.0  # seconds for the scheduler and workers to come up on a loaded machine


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env():
    # The workers run this Python with this process's path (where distributed
    # is), as a cluster node would with `pip install distributed numpy embreex`.
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    return env


def start_worker(address, name):
    """A ``dask worker`` process without a nanny: killing it loses the worker
    for good (a nanny would restart it)."""
    return subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--no-nanny",
                             "--no-dashboard", "--name", name, "--death-timeout", "60"],
                            env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait_for_workers(address, n, timeout=START_TIMEOUT):
    with distributed.Client(address, timeout=timeout, set_as_default=False) as client:
        client.wait_for_workers(n, timeout=timeout)


def stop(procs):
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            pass


@pytest.fixture(scope="module")
def cluster():
    """tcp address of a scheduler with two single-threaded workers."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard", "--idle-timeout", "900"],
                              env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs += [start_worker(address, f"w{i}") for i in range(2)]
        wait_for_workers(address, 2)
        yield address, procs
    finally:
        stop(procs)


def _fig7(n):
    sc = fig7_scene("triangle")
    verts, tris = sc.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend="embree")
    return sc, vis, OccluderBounds(verts, tris), PointSet(*sc.floor_grid(n))


def _same(a, b):
    assert np.array_equal(a.unshadowed, b.unshadowed) and np.array_equal(a.shadowed, b.shadowed)
    assert np.array_equal(a.tests, b.tests) and np.array_equal(a.config, b.config)
    assert list(a.config_counts.items()) == list(b.config_counts.items())


def test_addresses_are_checked():
    assert parse_address("local:3") == ("local", 3)
    assert parse_address("10.0.0.5:8786") == ("remote", "tcp://10.0.0.5:8786")
    assert parse_address("tls://farm:8786") == ("remote", "tls://farm:8786")
    for bad in ("local:0", "local:x", "tcp://nohost", "http://a:1", ""):
        with pytest.raises(ValueError, match="tcp://HOST:PORT|local:N"):
            parse_address(bad)


def test_the_core_travels_as_a_versioned_package(tmp_path):
    import zipfile

    path, name = dask_pool.write_core_zip(str(tmp_path))
    assert name == dask_pool.core_package_name() and name.startswith("_penumbra_core_")
    names = zipfile.ZipFile(path).namelist()
    assert f"{name}/parallel/tasks.py" in names and f"{name}/__init__.py" in names
    assert all(n.startswith(f"{name}/") and n.endswith(".py") for n in names)
    # A changed core is another package: two add-on versions share a cluster.
    other = tmp_path / "core"
    import shutil

    shutil.copytree(dask_pool.core_dir(), other, ignore=shutil.ignore_patterns("__pycache__"))
    (other / "light.py").write_text((other / "light.py").read_text() + "\n# changed\n")
    assert dask_pool.core_package_name(str(other)) != name


def test_dask_bake_gives_the_bytes_of_a_local_bake(cluster):
    address, _ = cluster
    sc, vis, bounds, ps = _fig7(64)
    s = Settings.preset("standard")
    local = bake_points(ps, [sc.light], vis, s, chunk_points=512, occluder_bounds=bounds)
    with DaskPool(address, scene_payload_for(vis, [sc.light], s, bounds)) as pool:
        assert pool.workers == 2
        remote = PointBaker(ps, [sc.light], vis, s, 512, bounds, pool).run()
        # The workers ran the core from the uploaded zip: never bpy, mathutils or the add-on.
        loaded = pool.client.run(lambda: sorted(m for m in __import__("sys").modules
                                                if m.split(".")[0] in ("bpy", "mathutils", "penumbra")))
        assert set(map(tuple, loaded.values())) == {()}
    _same(local, remote)


def test_an_unreachable_scheduler_is_a_clear_error():
    sc, vis, bounds, ps = _fig7(4)
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.perf_counter()
    with pytest.raises(DaskUnavailable, match=rf"cannot reach the Dask scheduler at {address}: .*"
                                              r"bake locally by leaving out --dask"):
        DaskPool(address, scene_payload_for(vis, [sc.light], Settings.preset("draft"), bounds), connect_timeout=2.0)
    assert time.perf_counter() - t0 < 30.0


def test_workers_with_another_numpy_are_refused(cluster, monkeypatch):
    address, _ = cluster
    sc, vis, bounds, ps = _fig7(4)
    here = dask_pool.environment()
    monkeypatch.setattr(dask_pool, "environment", lambda: {**here, "numpy": "0.0.1"})
    with pytest.raises(DaskUnavailable, match=r"has numpy \S+ \(here 0\.0\.1\): its results could differ"):
        DaskPool(address, scene_payload_for(vis, [sc.light], Settings.preset("draft"), bounds))


def test_a_cluster_that_refuses_the_core_is_a_clear_error(cluster, monkeypatch):
    """The upload of the core to the scheduler and the workers fails (a
    scheduler that refuses plugins, say): the bake stops before any task,
    saying what could not be sent and where."""
    import distributed

    address, _ = cluster
    sc, vis, bounds, ps = _fig7(4)

    def refuse(self, plugin, name=None, **kwargs):
        raise OSError("plugins are not allowed here")

    monkeypatch.setattr(distributed.Client, "register_plugin", refuse)
    with pytest.raises(DaskUnavailable, match=rf"cannot send Penumbra's core to the Dask workers at {address}: "
                                              r"OSError: plugins are not allowed here"):
        DaskPool(address, scene_payload_for(vis, [sc.light], Settings.preset("draft"), bounds))


def test_a_failing_task_is_a_clear_error(cluster):
    address, _ = cluster
    sc, vis, bounds, ps = _fig7(4)
    with DaskPool(address, scene_payload_for(vis, [sc.light], Settings.preset("draft"), bounds)) as pool:
        pool.submit({"index": 0, "points": "not points", "normals": None, "query_ids": None, "prev": None})
        with pytest.raises(WorkerError, match=r"a Dask task \(.*chunk-0\) failed: "):
            for _ in range(400):
                pool.poll(0.05)


def test_local_n_starts_and_stops_its_own_cluster():
    sc, vis, bounds, ps = _fig7(16)
    s = Settings.preset("draft")
    local = bake_points(ps, [sc.light], vis, s, chunk_points=64, occluder_bounds=bounds)
    pool = DaskPool("local:2", scene_payload_for(vis, [sc.light], s, bounds))
    try:
        procs = list(pool.cluster.processes)
        assert pool.workers == 2 and len(procs) == 3  # a scheduler and two workers
        remote = PointBaker(ps, [sc.light], vis, s, 64, bounds, pool).run()
    finally:
        pool.close()
    _same(local, remote)
    assert all(p.poll() is not None for p in procs)  # none left running


# -- through a real bake: the job, the command line ----------------------------

LAUNCH = pathlib.Path(__file__).resolve().parents[1] / "tools" / "launch.py"


@pytest.fixture(scope="module")
def fig7_blend(tmp_path_factory):
    bpy = pytest.importorskip("bpy")
    from penumbra.dev import demo

    demo.build_fig7_scene("triangle")
    path = tmp_path_factory.mktemp("blend") / "fig7.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def _bake(blend, out, *extra):
    return subprocess.run([sys.executable, str(LAUNCH), "bake", str(blend), "--output", str(out), "--objects", "Floor",
                           "--resolution", "256", "--seed", "4", "--quiet", *extra],
                          capture_output=True, text=True, timeout=600)


def test_the_command_line_on_dask_gives_the_bytes_of_a_local_bake(cluster, fig7_blend, tmp_path):
    """The Fig. 7 floor at 256² through --dask tcp://127.0.0.1:PORT."""
    address, _ = cluster
    local = _bake(fig7_blend, tmp_path / "local", "--workers", "1")
    assert local.returncode == 0, local.stderr
    remote = _bake(fig7_blend, tmp_path / "dask", "--dask", address)
    assert remote.returncode == 0, remote.stderr
    assert same_file(tmp_path / "local" / "Floor_shadow.exr", tmp_path / "dask" / "Floor_shadow.exr")
    assert stats_without_timings(tmp_path / "local" / "Scene_stats.json") == (
        stats_without_timings(tmp_path / "dask" / "Scene_stats.json"))
    assert json.loads((tmp_path / "dask" / "Scene_stats.json").read_text())["settings"]["workers"] == 2


def test_a_closed_port_is_a_clear_error_with_nothing_written(fig7_blend, tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    out = tmp_path / "out"
    p = _bake(fig7_blend, out, "--dask", address)
    assert p.returncode == 1
    assert f"cannot reach the Dask scheduler at {address}: " in p.stderr
    assert "bake locally by leaving out --dask" in p.stderr
    assert not out.exists()  # not even the output folder


def test_a_worker_killed_half_way_gives_the_same_maps(cluster):
    """A third worker joins, takes tasks and is killed with work left:
    Dask reruns its tasks on the other two; the maps are the local bake's."""
    bpy = pytest.importorskip("bpy")
    from penumbra.dev import demo
    from penumbra.pipeline.lightmap_job import LightmapJob
    from penumbra.pipeline.request import BakeRequest

    address, _ = cluster
    demo.build_fig7_scene("triangle")
    # 192²: one band, the job's last, in its smallest tasks (about 1024 texels) for three workers.
    req = BakeRequest(objects=["Floor"], resolution=192, write_images=False, seed=2, chunk_points=4096)
    local = LightmapJob(bpy.context, dataclasses.replace(req, workers=1)).run()
    extra = start_worker(address, "doomed")
    try:
        wait_for_workers(address, 3)
        job = LightmapJob(bpy.context, dataclasses.replace(req, dask=address))
        assert job.workers == 3
        client = job._pool.client
        (doomed,) = [w for w, info in client.scheduler_info()["workers"].items() if info["name"] == "doomed"]
        # Half-way: some chunks merged, and the doomed worker holds tasks.
        while job._baker is None or job._baker.next_chunk == 0 or not client.processing([doomed])[doomed]:
            assert not job.step(), "the bake ended before the worker could be killed"
        extra.kill()
        extra.wait(timeout=10)
        remote = job.run()
    finally:
        stop([extra])
    assert np.array_equal(local.arrays["Floor/shadow"], remote.arrays["Floor/shadow"])


def test_cancel_releases_every_task_on_the_cluster(cluster):
    """Esc in Blender, Ctrl+C in a shell: the job's cancel cancels its
    futures; the scheduler keeps none of its tasks."""
    bpy = pytest.importorskip("bpy")
    from penumbra.dev import demo
    from penumbra.pipeline.lightmap_job import LightmapJob
    from penumbra.pipeline.request import BakeRequest

    address, _ = cluster
    demo.build_fig7_scene("triangle")
    job = LightmapJob(bpy.context, BakeRequest(objects=["Floor"], resolution=192, write_images=False,
                                               chunk_points=4096, dask=address))
    job.step()  # the band's tasks are on the cluster
    t0 = time.perf_counter()
    job.cancel()
    assert time.perf_counter() - t0 < 10.0 and job._pool is None

    def penumbra_tasks(dask_scheduler):
        return sorted(k for k in dask_scheduler.tasks if str(k).startswith("penumbra-"))

    with distributed.Client(address, timeout=30, set_as_default=False) as client:
        for _ in range(100):  # the scheduler forgets a cancelled task within moments
            if not client.run_on_scheduler(penumbra_tasks):
                break
            time.sleep(0.1)
        assert client.run_on_scheduler(penumbra_tasks) == []


def test_workers_with_other_simd_code_paths_are_a_warning(cluster, monkeypatch):
    address, _ = cluster
    sc, vis, bounds, ps = _fig7(4)
    monkeypatch.setattr(dask_pool, "simd_features", lambda: ["NOT_THIS_CPU"])
    with DaskPool(address, scene_payload_for(vis, [sc.light], Settings.preset("draft"), bounds)) as pool:
        (warning,) = pool.warnings
    assert warning.startswith("2 Dask worker(s) (tcp://127.0.0.1:") and "differ in the last bit" in warning
    assert dask_pool.simd_features() == sorted(dask_pool.simd_features())


def test_without_distributed_the_message_says_how_to_get_it(monkeypatch):
    """The add-on does not bundle distributed: a --dask bake without it says
    what to install, and how to bake without it."""
    sc, vis, bounds, ps = _fig7(4)
    monkeypatch.setitem(sys.modules, "distributed", None)  # importing it now fails
    with pytest.raises(DaskUnavailable, match=r"baking on Dask needs the 'distributed' package .*"
                                              r"python -m pip install distributed.*leaving out --dask"):
        DaskPool("local:1", scene_payload_for(vis, [sc.light], Settings.preset("draft"), bounds))
