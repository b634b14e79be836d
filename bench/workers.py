"""Does a second core pay? The Fig. 7 floor baked in 1 process and with 2 worker processes.

    .venv/bin/python bench/workers.py [--n 256] [--workers 2] [--repeats 3] [--chunk 8192] [--job] [--room 128]

Chunks of rows are independent, so worker processes (``core/parallel/process_pool.py``)
bake them at once; the answer is bit-identical (checked here). Prints, for
the Embree backend and ``--quality`` (the default preset, standard), the best of ``--repeats`` wall
times of each, interleaved (1, W cold, W warm, 1, ...) so drift in the
machine's load hits all, their ratios (and, "paired", the median over
repeats of the ratio within a repeat) -- *cold*: the session's first bake,
which starts the workers; *warm*: the next bake, which takes the workers the
last one parked -- what ``--workers`` processes of pure Python gain
on the machine meanwhile (its ceiling under the current load) and what as
many copies of the 1-process bake, each in its own process, gain (the
ceiling for this very work: caches and memory traffic included), the CPU
seconds of each (which the load of other programs does not change), and the cost of the processes themselves:
starting the pool (interpreters, numpy, the scene) and the round trip of a
task (pickling, pipes, wake-ups) beyond its baking. ``--job`` adds the
demo's floor through a BakeJob; ``--room RES`` adds ``bench/room.py``'s room
(three receivers, three lights of different shapes, contact, linked
duplicates) through the API, each bake in a fresh process, so its workers
start cold, as on the command line.
"""
import argparse
import os
import subprocess
import sys
import time

import numpy as np
from _common import fig7_floor, penumbra, write_benchmark_section  # noqa: F401  (loads the package)

from penumbra.core.parallel.point_baker import PointBaker, bake_points, scene_payload_for
from penumbra.core.parallel.process_pool import ProcessPool, parked_worker_pids, release_idle_workers
from penumbra.core.parallel.tasks import make_task


def _wall(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


_SPIN = "x = 0\nfor i in range(6_000_000): x += i"


def _ceiling(w: int) -> float:
    """What ``w`` processes get from this machine right now: ``w`` x the wall
    time of one pure-Python spin over that of ``w`` spins at once (2.0 on two
    idle cores; less while other programs share them)."""
    def spins(k):
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(k)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0
    return w * spins(1) / spins(w)


def _copy_child(args):
    """One copy of the 1-process bake (``_bake_ceiling``): load, bake once to
    warm up, say "ready", bake again on "go", print its wall seconds."""
    scene, vis, bounds, ps, s = fig7_floor(args.n, args.quality)
    bake = lambda: bake_points(ps, [scene.light], vis, s, args.chunk, bounds)  # noqa: E731
    bake()
    print("ready", flush=True)
    sys.stdin.readline()
    t0 = time.perf_counter()
    bake()
    print(time.perf_counter() - t0, flush=True)


def _bake_ceiling(args, w: int) -> float:
    """What ``w`` copies of this very bake get from the machine right now,
    each in its own process (no pool, nothing shared): ``w`` x the wall time
    of one alone over that of the slowest of ``w`` started together. Unlike
    the spin, it includes what two bakes cost each other in caches and
    memory traffic: a pool at this figure loses nothing of its own."""
    def copies(k):
        cmd = [sys.executable, os.path.abspath(__file__), "--copy-child", "--n", str(args.n), "--chunk",
               str(args.chunk), "--quality", args.quality]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}  # as the workers
        procs = [subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
                 for _ in range(k)]
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise SystemExit(f"a copy of the bake failed to start (exit {p.wait()})")
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        return max(float(p.communicate()[0]) for p in procs)
    return w * copies(1) / copies(w)


def _paired(ones, others) -> float:
    """The median over repeats of 1 process's time over the other's in the
    same repeat: runs seconds apart share the machine's state, so this moves
    less with the load than the ratio of the bests (a best can come from a
    quiet moment the other never had)."""
    return float(np.median([a / b for a, b in zip(ones, others)]))


def _cpu():
    """CPU seconds of this process and of its finished (waited-for) children."""
    t = os.times()
    return t.user + t.system, t.children_user + t.children_system


def _workers_cpu() -> float:
    """CPU seconds the parked workers have used in their lives (Linux
    /proc): parked, they are not reaped, so ``os.times`` does not see them."""
    total = 0.0
    for pid in parked_worker_pids():
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _job(args):
    """1 vs ``--workers`` through a real BakeJob on the demo's Fig. 7 scene."""
    import bpy

    from penumbra.dev import demo
    from penumbra.pipeline.lightmap_job import BakeJob
    from penumbra.pipeline.request import BakeRequest

    demo.build_fig7_scene("triangle")
    runs = (1, "cold", "warm")
    times, out = {k: [] for k in runs}, {}
    for _ in range(args.repeats):
        release_idle_workers()
        for k in runs:
            req = BakeRequest(objects=["Floor"], resolution=args.n, quality=args.quality, write_images=False,
                              workers=1 if k == 1 else args.workers, backend="embree")
            out[k], sec = _wall(lambda req=req: BakeJob(bpy.context, req).run())
            times[k].append(sec)
        release_idle_workers()
    t1, tc, tw = min(times[1]), min(times["cold"]), min(times["warm"])
    same = all(np.array_equal(out[1].arrays["Floor/shadow"], out[k].arrays["Floor/shadow"]) for k in runs)
    return (f"BakeJob (the panel's, the command line's and the API's path), demo floor {args.n}², {args.quality}: "
            f"1 process {t1:.2f} s; {args.workers} workers warm {tw:.2f} s, x{t1 / tw:.2f} (paired x"
            f"{_paired(times[1], times['warm']):.2f}); cold {tc:.2f} s, x{t1 / tc:.2f} (paired x"
            f"{_paired(times[1], times['cold']):.2f}); bit-identical: {same}")


def _room(args):
    """1 vs ``--workers`` on the room, each bake a fresh process (``room.run_penumbra``), interleaved."""
    import room

    w = args.workers
    times, arrays, ceilings = {1: [], w: []}, {}, []
    for _ in range(args.repeats):
        ceilings.append(_ceiling(w))
        for k in (1, w):
            arrays[k], stats = room.run_penumbra(args.room, workers=k)
            if stats["settings"]["workers"] != k:
                raise SystemExit(f"--room {args.room}: the bake used {stats['settings']['workers']} process(es), "
                                 f"not {k} (too few texels for workers)")
            times[k].append(stats["wall_seconds"])
    same = all(np.array_equal(arrays[1][n], arrays[w][n]) for n in arrays[1])
    t1, tw = min(times[1]), min(times[w])
    return (f"the room (bench/room.py) at {args.room}² x {len(arrays[1])} receivers, standard, each bake a fresh "
            f"process (cold workers): 1 process {t1:.2f} s, {w} workers {tw:.2f} s, x{t1 / tw:.2f} (paired "
            f"x{_paired(times[1], times[w]):.2f}; all: 1 process "
            f"{' '.join(f'{t:.2f}' for t in times[1])}, {w} workers {' '.join(f'{t:.2f}' for t in times[w])}); "
            f"bit-identical: {same}; the machine's ceiling meanwhile x{min(ceilings):.2f} to x{max(ceilings):.2f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunk", type=int, default=8192, help="points per chunk (= per task)")
    ap.add_argument("--quality", default="standard")
    ap.add_argument("--doc", action="store_true", help="write the figures as a section of docs/benchmark.md")
    ap.add_argument("--job", action="store_true",
                    help="also bake the floor of the demo's Blender scene through BakeJob (the panel's, the "
                         "command line's and the API's path: bands, rasterising, default chunks)")
    ap.add_argument("--copy-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--room", type=int, metavar="RES",
                    help="also bake bench/room.py's room at RES² per receiver, 1 vs --workers, each in a fresh process")
    args = ap.parse_args()
    if args.copy_child:
        return _copy_child(args)
    scene, vis, bounds, ps, s = fig7_floor(args.n, args.quality)
    lights = [scene.light]
    w = args.workers
    runs = (1, "cold", "warm")
    times, cpu, results, ceilings, bake_ceilings = {k: [] for k in runs}, {k: [] for k in runs}, {}, [], []
    for _ in range(args.repeats):
        ceilings.append(_ceiling(w))
        bake_ceilings.append(_bake_ceiling(args, w))
        release_idle_workers()
        for k in runs:  # the pool's start-up is in cold W's time: a first bake pays it too
            c0, before = _cpu()[0], _workers_cpu()
            results[k], sec = _wall(lambda k=k: bake_points(ps, lights, vis, s, args.chunk, bounds,
                                                            1 if k == 1 else w))
            times[k].append(sec)
            cpu[k].append((_cpu()[0] - c0, _workers_cpu() - before))
        release_idle_workers()
    t1, tc, tw = min(times[1]), min(times["cold"]), min(times["warm"])
    cpu1 = min(a + b for a, b in cpu[1])
    cpu_parent, cpu_children = min(cpu["cold"], key=sum)  # cold: the whole life of the workers so far
    cpu_warm_parent, cpu_warm_children = min(cpu["warm"], key=sum)
    a = results[1]
    same = all(np.array_equal(a.shadowed, b.shadowed) and np.array_equal(a.unshadowed, b.unshadowed)
               and np.array_equal(a.tests, b.tests) and np.array_equal(a.config, b.config)
               and list(a.config_counts.items()) == list(b.config_counts.items())
               for b in (results["cold"], results["warm"]))
    n_tasks = len(PointBaker(ps, lights, vis, s, args.chunk, bounds).chunks)
    with ProcessPool(w, scene_payload_for(vis, lights, s, bounds)) as pool:
        pool_chunks = PointBaker(ps, lights, vis, s, args.chunk, bounds, pool).chunks
    n_pool_tasks = len(pool_chunks)

    # What two idle cores would give: the CPU seconds of each of the pool's
    # tasks (baked here one by one), scheduled as the pool does (a free
    # worker takes the next task), plus one worker's start-up.
    here = PointBaker(ps, lights, vis, s, args.chunk, bounds)
    here.chunks = pool_chunks
    task_cpu = []
    while not here.done:
        c0 = time.process_time()
        here.step()
        task_cpu.append(time.process_time() - c0)
    free = [0.0] * w
    for c in task_cpu:
        free[free.index(min(free))] += c
    makespan = max(free)

    # The processes' own cost: start-up (to the first answer of a 1-point
    # task on every worker), and per task the round trip (pickling, pipes,
    # the feeder thread, waking up) = wall time of a task sent alone to a
    # warm worker minus the time the worker spent baking it.
    payload = scene_payload_for(vis, lights, s, bounds)
    one_point = make_task(0, ps.points[:1], ps.normals[:1], ps.query_ids[:1], np.full(1, -1))
    starts, start_cpus, trips = {"cold": [], "warm": []}, {"cold": [], "warm": []}, []
    for _ in range(args.repeats):
        release_idle_workers()
        for kind in ("cold", "warm"):  # warm: the workers the cold pool parked
            t0, before = time.perf_counter(), _workers_cpu()
            with ProcessPool(w, payload) as pool:
                for i in range(w):
                    pool.submit(dict(one_point, index=i))
                got = 0
                while got < w:
                    got += len(pool.poll(1.0))
                starts[kind].append(time.perf_counter() - t0)
            deadline = time.monotonic() + 30.0  # one still starting when both answers came parks once ready
            while len(parked_worker_pids()) < w and time.monotonic() < deadline:
                time.sleep(0.01)
            start_cpus[kind].append((_workers_cpu() - before) / w)
        with ProcessPool(1, payload) as pool:
            pool.submit(one_point)
            pool.poll(60.0)  # warm
            baker = PointBaker(ps, lights, vis, s, args.chunk, bounds)  # in-process chunks: the sizes timed above
            for i in range(min(4, len(baker.chunks))):
                t0 = time.perf_counter()
                pool.submit(baker.task(i))
                res = []
                while not res:
                    res = pool.poll(1.0)
                trips.append(time.perf_counter() - t0 - res[0]["seconds"])
    release_idle_workers()
    report = []
    say = lambda line: (report.append(line), print(line))  # noqa: E731
    say(f"Fig. 7 {args.n}², {type(vis).__name__}, {args.quality}, chunks of <= {args.chunk} points "
          f"({n_tasks} in 1 process, {n_pool_tasks} tasks for {w} workers): "
          f"1 process {t1:.2f} s; {w} workers, warm (parked by the last bake) {tw:.2f} s, speed-up "
          f"x{t1 / tw:.2f} (paired x{_paired(times[1], times['warm']):.2f}); cold (started by this bake) {tc:.2f} s, "
          f"x{t1 / tc:.2f} (paired x{_paired(times[1], times['cold']):.2f}); bit-identical: {same}")
    say(f"the machine's ceiling meanwhile ({w} pure-Python spins against 1): "
          f"x{min(ceilings):.2f} to x{max(ceilings):.2f} (x{w:.2f} when idle); {w} copies of the 1-process "
          f"bake, each in its own process, against 1: x{min(bake_ceilings):.2f} to x{max(bake_ceilings):.2f}")
    say(f"CPU seconds (best run; load-independent): 1 process {cpu1:.2f}; {w} workers cold {cpu_children:.2f} "
          f"in the workers + {cpu_parent:.2f} in this process (x{(cpu_children + cpu_parent) / cpu1:.2f} the work), "
          f"warm {cpu_warm_children:.2f} + {cpu_warm_parent:.2f} (x{(cpu_warm_children + cpu_warm_parent) / cpu1:.2f}; "
          f"on {w} idle cores the speed-up would be at most x{w * cpu1 / (cpu_warm_children + cpu_warm_parent):.2f})")
    for kind in ("cold", "warm"):
        start_cpu = min(start_cpus[kind])
        say(f"on {w} idle cores, {kind} (task CPU seconds scheduled as the pool does, plus {start_cpu:.2f} s "
            f"start-up per worker): {sum(task_cpu):.2f} s of tasks in {makespan:.2f} s, "
            f"speed-up about x{sum(task_cpu) / (makespan + start_cpu):.2f}")
    say(f"tasks {' '.join(f'{c:.2f}' for c in task_cpu)} s")
    if args.job:
        say(_job(args))
    if args.room:
        say(_room(args))
    say(f"process cost: pool start {min(starts['cold']):.2f} s cold, {min(starts['warm']):.2f} s warm ({w} workers), "
          f"round trip per task {1e3 * float(np.median(trips)):.1f} ms (median of {len(trips)}; "
          f"a {args.chunk}-point task bakes in about {1e3 * t1 / n_tasks:.0f} ms)")
    if args.doc:
        write_benchmark_section("workers", "Two worker processes against one (`bench/workers.py`)", report)


if __name__ == "__main__":
    main()
