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
