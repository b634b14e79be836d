"""Does a second Dask worker pay, and what does a task cost on Dask? The Fig. 7 floor on a local Dask cluster.

    PYTHONPATH=... .venv/bin/python bench/dask_workers.py [--n 1024] [--quality standard] [--repeats 1]

Bakes the floor's ``--n``² points through ``core/parallel/dask_pool.py`` on a
``local:1`` and a ``local:2`` cluster (single-threaded worker processes,
the product's ``--dask local:N``), interleaved (1, 2, 1, 2, ...) so drift in
the machine's load hits both, and prints:

- the wall time of each (best of ``--repeats``; cluster start-up excluded,
  printed apart) and the speed-up of 2 workers over 1, with the bytes of
  both checked equal (the tests check them against a local bake);
- the machine's ceiling meanwhile (``bench/workers.py``'s pure-Python spins:
  x2.00 on two idle cores, less while other programs share them);
- the per-task overhead: tasks of the bake's own size sent one at a time to
  a warm worker, the round trip minus the seconds the worker spent baking
  (scheduling, serialising and moving the points and the result); and the
  same for a 1-point task (the fixed part).
"""
import argparse
import time

import numpy as np
from _common import fig7_floor, penumbra  # noqa: F401  (loads the package)
from workers import _ceiling  # the same yardstick as the process-pool benchmark

from penumbra.core.parallel.dask_pool import DaskPool
from penumbra.core.parallel.point_baker import PointBaker, scene_payload_for
from penumbra.core.parallel.tasks import make_task


def _same(a, b) -> bool:
    return (np.array_equal(a.shadowed, b.shadowed) and np.array_equal(a.unshadowed, b.unshadowed)
            and np.array_equal(a.tests, b.tests) and np.array_equal(a.config, b.config))


def _overhead(pool, baker, count):
    """Median (round trip − worker's baking seconds) of ``count`` tasks sent
    alone, and the median task's baking seconds."""
    trips, bakes = [], []
    for i in range(count):
        t0 = time.perf_counter()
        pool.submit(baker.task(i % len(baker.chunks)))
        res = []
        while not res:
            res = pool.poll(1.0)
        trips.append(time.perf_counter() - t0 - res[0]["seconds"])
        bakes.append(res[0]["seconds"])
    return float(np.median(trips)), float(np.median(bakes))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024, help="floor points per side (1024: a 1024² bake)")
    ap.add_argument("--quality", default="standard")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=32768, help="points per chunk at most (the bake's default)")
    ap.add_argument("--overhead-tasks", type=int, default=8)
    args = ap.parse_args()
    scene, vis, bounds, ps, s = fig7_floor(args.n, args.quality)
    lights = [scene.light]
    payload = scene_payload_for(vis, lights, s, bounds)

    times, starts, results, ceilings, tasks = {1: [], 2: []}, {1: [], 2: []}, {}, [], {}
    for _ in range(args.repeats):
        ceilings.append(_ceiling(2))
        for k in (1, 2):
            t0 = time.perf_counter()
            with DaskPool(f"local:{k}", payload) as pool:
                starts[k].append(time.perf_counter() - t0)
                baker = PointBaker(ps, lights, vis, s, args.chunk, bounds, pool)
                tasks[k] = len(baker.chunks)
                t1 = time.perf_counter()
                results[k] = baker.run()
                times[k].append(time.perf_counter() - t1)
        ceilings.append(_ceiling(2))
    with DaskPool("local:1", payload) as pool:
        sized = PointBaker(ps, lights, vis, s, args.chunk, bounds, pool)  # the chunks the 2-worker bake had
        sized.chunks = PointBaker(ps, lights, vis, s, args.chunk, bounds, type("P", (), {"workers": 2})()).chunks
        _overhead(pool, sized, 1)  # warm: the worker has built the scene
        per_task, task_bake = _overhead(pool, sized, args.overhead_tasks)
        one = make_task(0, ps.points[:1], ps.normals[:1], ps.query_ids[:1], np.full(1, -1))
        tiny = type("B", (), {"chunks": [0], "task": staticmethod(lambda i: one)})()
        per_tiny, _ = _overhead(pool, tiny, args.overhead_tasks)
    t1, t2 = min(times[1]), min(times[2])
    task_points = len(ps) // max(1, len(sized.chunks))
    print(f"Fig. 7 floor {args.n}² ({len(ps)} points), Embree, {args.quality}, on a local Dask cluster of "
          f"single-threaded worker processes: 1 worker {t1:.2f} s ({tasks[1]} tasks), 2 workers {t2:.2f} s "
          f"({tasks[2]} tasks), speed-up x{t1 / t2:.2f}; bytes equal: {_same(results[1], results[2])}")
    print(f"cluster start-up (scheduler, workers, core upload, scene scatter): 1 worker {min(starts[1]):.2f} s, "
          f"2 workers {min(starts[2]):.2f} s")
    print(f"the machine's ceiling meanwhile (2 pure-Python spins against 1): x{min(ceilings):.2f} to "
          f"x{max(ceilings):.2f} (x2.00 when idle)")
    mean_task = t1 / max(1, tasks[1])
    print(f"per-task overhead on a warm worker (round trip minus baking, median of {args.overhead_tasks}): "
          f"{1e3 * per_task:.1f} ms for a {task_points}-point task (the tasks timed bake in {task_bake:.2f} s; "
          f"the bake's mean task on 1 worker took {mean_task:.2f} s: overhead {100 * per_task / mean_task:.1f} %), "
          f"{1e3 * per_tiny:.1f} ms for a 1-point task (the fixed part)")


if __name__ == "__main__":
    main()
