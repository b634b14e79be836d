"""Several point sets in flight on one pool (core/parallel/batches.py), and
the job sending the next band while the last chunks of one bake.

The pools here are stand-ins that bake each task in this process with the
one shading code path (``tasks.shade_chunk``) and release results one at a
time, oldest first, so when a worker "frees up" is fixed and the test is
the same on every machine.
"""
import numpy as np
import pytest

from penumbra.core.parallel import tasks
from penumbra.core.parallel.batches import BatchRouter


class OneAtATime:
    """A pool of ``workers`` that answers one task per ``poll`` (or, with
    ``run``, echoes the task's index only); records what was sent."""

    def __init__(self, workers=2, run=None):
        self.workers, self.run = workers, run
        self.queue, self.sent, self.events = [], [], []

    def submit(self, task):
        self.sent.append(task["index"])
        self.events.append(("sent", task["index"]))
        self.queue.append(task)

    def poll(self, timeout=0.05):
        if not self.queue:
            return []
        task = self.queue.pop(0)
        self.events.append(("answered", task["index"]))
        return [self.run(task) if self.run else {"index": task["index"]}]

    def close(self, park=False):
        pass


def test_each_channel_gets_its_own_results_with_its_own_indices():
    pool = OneAtATime(workers=2)
    router = BatchRouter(pool)
    a, b = router.channel(), router.channel()
    for i in range(3):
        a.submit({"index": i})
    b.submit({"index": 0})
    b.submit({"index": 1})
    assert len(set(pool.sent)) == 5  # the batch rides in the index: no two tasks alike on the pool
    got_b = []
    while len(got_b) < 2:
        got_b += [r["index"] for r in b.poll()]  # a's results arrive first and are held for it
    assert got_b == [0, 1]
    assert [r["index"] for r in a.poll()] == [0, 1, 2]
    assert a.poll() == [] and b.poll() == []
    with pytest.raises(ValueError, match="out of range"):
        a.submit({"index": 1 << 32})


bpy = pytest.importorskip("bpy")

from penumbra.core.parallel.point_baker import PointBaker  # noqa: E402
from penumbra.dev import demo  # noqa: E402
from penumbra.pipeline.job import Job  # noqa: E402
from penumbra.pipeline.lightmap_job import LightmapJob  # noqa: E402
from penumbra.pipeline.request import BakeRequest  # noqa: E402


def test_the_next_band_goes_out_while_the_last_chunks_bake_and_changes_nothing(monkeypatch):
    demo.build_fig7_scene("triangle")
    request = dict(objects=["Floor"], resolution=96, write_images=False, seed=2, chunk_points=128)
    one = LightmapJob(bpy.context, BakeRequest(workers=1, **request)).run()
    monkeypatch.setattr(Job, "PROCESS_MIN_POINTS", 0)
    monkeypatch.setattr(PointBaker, "MIN_TASK_POINTS", 96)
    monkeypatch.setattr(PointBaker, "LAST_MIN_TASK_POINTS", 48)
    pools = []

    def start_pool(job):
        payload = tasks.scene_payload(*job._occluders, job.lights, job.settings, "embree",
                                      job.visibility.segment_epsilon, job.occluder_bounds.params)
        lights, vis, settings, bounds = tasks.prepare(payload)
        pools.append(OneAtATime(2, lambda t: tasks.shade_chunk(t, lights, vis, settings, bounds)))
        return pools[-1]

    monkeypatch.setattr(Job, "_start_pool", start_pool)
    job = LightmapJob(bpy.context, BakeRequest(workers=2, **request))
    assert job.total_steps >= 3
    two = job.run()
    assert np.array_equal(one.arrays["Floor/shadow"], two.arrays["Floor/shadow"])
    assert one.stats["tests_per_texel_histogram"] == two.stats["tests_per_texel_histogram"]
    assert one.stats["configuration_counts"] == two.stats["configuration_counts"]
    # Each band's chunks went out once the band before it had sent its
    # last chunk, before that band's last result came back.
    events = [(what, i >> 32) for what, i in pools[0].events]
    sizes = {b: sum(1 for what, c in events if what == "sent" and c == b) for _, b in events}
    assert sorted(sizes) == list(range(1, job.total_steps + 1))
    for b in sorted(sizes)[1:]:
        first = events.index(("sent", b))
        assert sum(1 for what, c in events[:first] if what == "sent" and c == b - 1) == sizes[b - 1]
        assert sum(1 for what, c in events[:first] if what == "answered" and c == b - 1) < sizes[b - 1]


def test_a_pools_chunks_are_cut_as_sent_by_the_work_seen(monkeypatch):
    """On a pool, a point set's chunks are cut as they are sent, at most
    ``IN_FLIGHT_PER_WORKER`` per worker ahead of the results: the first
    ones (nothing seen) at the floor, each later one to about
    ``TASK_TESTS`` tests at the heaviest tests per point back when it was
    cut; the bytes are those of fixed chunks in this process."""
    from penumbra.core.parallel.point_baker import PointBaker, PointSet, WorkSeen
    from penumbra.core.settings import Settings
    from penumbra.core.visibility.backends import make_visibility
    from penumbra.core.visibility.occluder_bounds import OccluderBounds
    from penumbra.dev.procedural_scenes import fig7_scene

    sc = fig7_scene("triangle")
    verts, tris = sc.occluder_mesh()
    vis, _ = make_visibility(verts, tris, backend="embree")
    bounds = OccluderBounds(verts, tris)
    ps = PointSet(*sc.floor_grid(64))
    s = Settings.preset("standard")
    fixed = PointBaker(ps, [sc.light], vis, s, 512, bounds).run()
    monkeypatch.setattr(PointBaker, "MIN_TASK_POINTS", 128)
    monkeypatch.setattr(PointBaker, "TASK_TESTS", 2048)
    pool = OneAtATime(2, lambda t: tasks.shade_chunk(t, [sc.light], vis, s, bounds))
    cuts = []  # (heaviest seen when cut, points, tasks in flight then)
    cut = PointBaker._cut

    def recording(self):
        seen, before = self.work.heaviest, len(self.chunks)
        made = cut(self)
        if made:
            a, b = self.chunks[-1]
            cuts.append((seen, b - a, before - self.next_chunk - len(self._arrived)))
        return made

    monkeypatch.setattr(PointBaker, "_cut", recording)
    work = WorkSeen()
    baker = PointBaker(ps, [sc.light], vis, s, 4096, bounds, pool, work=work)
    progress = [baker.progress]
    while not baker.step():
        progress.append(baker.progress)
    lazy = baker.result()
    assert progress[0] == 0.0 and baker.progress == 1.0 and progress == sorted(progress) and 0 < progress[-1] < 1
    for name in ("unshadowed", "shadowed", "tests", "config"):
        assert np.array_equal(getattr(fixed, name), getattr(lazy, name)), name
    assert max(n for _, _, n in cuts) <= PointBaker.IN_FLIGHT_PER_WORKER * pool.workers - 1
    assert [p for h, p, _ in cuts[:4]] == [128] * 4 and all(h is None for h, _, _ in cuts[:4])
    for heaviest, points, _ in cuts[4:-1]:  # the last one ends with the points
        bound = 4096 if heaviest == 0 else max(128, int(PointBaker.TASK_TESTS / heaviest))
        assert points <= bound + 64  # cut at the first row start past the bound
    # Light rows first, in large chunks; once heavy rows are back, small ones.
    light = max(p for h, p, _ in cuts[4:] if h < 5)
    heavy = max(p for h, p, _ in cuts[4:] if h > 50)
    assert light >= 512 and heavy == 128
    assert work.heaviest == max(float(lazy.tests[a:b].mean()) for a, b in baker.chunks)
    # A job's last point set: each chunk also at most a share of the points
    # not yet cut (guided), so they shrink to the floor by the end.
    monkeypatch.setattr(PointBaker, "LAST_MIN_TASK_POINTS", 64)
    monkeypatch.setattr(PointBaker, "TASK_TESTS", 1 << 22)  # the guided share alone
    baker = PointBaker(ps, [sc.light], vis, s, 4096, bounds, OneAtATime(2, pool.run), work=WorkSeen(), last=True)
    assert np.array_equal(baker.run().shadowed, fixed.shadowed)
    n, share = len(ps), PointBaker.TAIL_SHARE * 2
    sizes = [b - a for a, b in baker.chunks]
    assert len(sizes) >= 12  # 4 at the floor, then shrinking shares of what is left
    for (a, b) in baker.chunks[4:-1]:  # after the first ones, at the floor
        assert b - a <= max(64, -(-(n - a) // share)) + 64
    assert max(sizes) >= 512 and sizes[-2] <= 128  # large ones first, the floor by the end


def test_a_point_set_refuses_a_sweep_order_that_is_not_one():
    """``prev`` must name an earlier point of the row or be -1: anything
    else would chain TDF's coherence to a point not yet baked."""
    from penumbra.core.parallel.point_baker import PointSet

    pts, nrm, q = np.zeros((3, 3)), np.tile([0.0, 0.0, 1.0], (3, 1)), np.arange(3)
    PointSet(pts, nrm, q, np.array([-1, 0, 1]))
    for prev in ([-1, 0, -2], [-1, 2, 1], [0, 0, 1]):
        with pytest.raises(ValueError, match="earlier point"):
            PointSet(pts, nrm, q, np.array(prev))


def test_a_channel_takes_every_chunk_index_its_bits_hold_and_refuses_the_next():
    from penumbra.core.parallel import batches

    pool = OneAtATime()
    ch = BatchRouter(pool).channel()
    top = (1 << batches._INDEX_BITS) - 1
    for index in (0, batches._INDEX_BITS, top):
        ch.submit({"index": index})
        assert [r["index"] for r in ch.poll(0.0)] == [index]
    for index in (-1, top + 1):
        with pytest.raises(ValueError, match="out of range"):
            ch.submit({"index": index})
