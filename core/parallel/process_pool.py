"""Worker processes that bake ``tasks`` chunks on every core.

Threads gain little here: the per-light pipeline is mostly small-array
numpy code that holds the GIL. So chunks go to child processes, each a
fresh ``sys.executable`` (Blender's bundled Python inside Blender, the venv's
Python headless) started with ``-I -S`` (isolated: no environment
variables, no user site, not this folder on its path, no site module)
running this very file. The
child gets the parent's ``sys.path`` (where the extension's wheels such as
embreex are) and loads ``core/`` by file path under a private package name,
so it never imports bpy or the add-on's ``__init__``; then it receives a
scene payload, builds the backend, and answers tasks until its input
closes.

Messages are pickles of plain data (``tasks``' payload, tasks and results)
over the child's stdin and a private copy of its stdout (its fd 1 goes to
stderr, so a stray print cannot corrupt the stream). One feeder thread per
child writes a task, waits for the answer and takes the next task from the
shared queue: a free worker always takes the next chunk (load balance), and
the main thread never blocks on a pipe -- it only ``poll``s the results, so
a Blender timer keeps the UI live and Esc is seen at once. ``close`` kills
the children (the work is disposable: nothing is written by them), so a
cancel stops within milliseconds and leaves nothing running. A child that
dies or raises turns into ``WorkerError`` with its exit status or error
(the child prints the traceback on its stderr: Blender's console).

Start-up (an interpreter, numpy, the core: about 0.17 s of CPU per worker)
is paid once per session, not once per bake: a pool that finished its work
``close(park=True)``s its idle workers, which drop their scene and wait for
the next pool's payload (as loky's reusable executor does for joblib).
Parked workers exit after ``IDLE_SECONDS`` without a bake, when the add-on
is disabled (``release_idle_workers``), or when this process ends (their
input closes). A cancel or an error never parks: those workers are killed.
"""
from __future__ import annotations

import atexit
import os
import pickle
import queue
import subprocess
import sys
import threading
import time

_CHILD_PACKAGE = "_penumbra_worker_core"  # private: never the add-on's own name
# Each worker is one core's worth of work: BLAS thread pools in every worker
# oversubscribe the cores (measured: the Fig. 7 floor at 512 x 512, two
# workers 2.31 s with numpy's default threads, 2.02 s with one each).
ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
# glibc's allocator hands a freed block of more than its mmap threshold back
# to the system and maps it again for the next chunk, a page fault per 4 KiB
# touched, and its threshold only rises as blocks are freed. A worker keeps
# blocks up to 32 MiB in its heap instead (the most glibc 2.34 and older
# accept), and never trims it while it bakes; a parked worker hands it back
# (``_return_free_memory``). Measured on two workers: Fig. 7 512², system
# time of a cold bake 0.11 s against 0.24 s, 33k page faults against 120k,
# warm 0.02-0.06 s against 0.08-0.12 s; the room at 128² (bench/room.py
# --memory-only), 6.1-6.7 s against 6.5-7.1 s. Each worker's peak is the
# same (about 200 MiB in the room), but each now holds it until the bake
# ends, so the process tree's peak is higher: 704 MiB against 632. A trim
# threshold alone would be worse (it freezes the mmap threshold at 128 KiB:
# 3x the faults). Other C libraries ignore the variable. Dask's workers are
# left to Dask, which manages their memory itself.
_KEEP_FREED_MEMORY = "glibc.malloc.mmap_threshold=33554432:glibc.malloc.trim_threshold=1073741824"

_START_TIMEOUT = 120.0  # seconds a child may take to import numpy and build the scene
# How long a parked worker waits for the next bake: an artist's
# bake-tweak-bake loop, with a bound on the memory idle workers hold (each
# about 48 MB once its scene is dropped, measured on Linux after a 512² bake
# that peaked at 106 MB). loky's reusable executor uses 300 s.
IDLE_SECONDS = 300.0


class WorkerError(RuntimeError):
    """A worker process failed (died, or raised while baking)."""


def worker_environment() -> dict:
    """The environment a worker process starts with: this process's, one
    BLAS thread, and the allocator keeping freed memory for the next chunk
    (tunables the user set come after Penumbra's, so theirs win)."""
    own = os.environ.get("GLIBC_TUNABLES")
    return {**os.environ, **ONE_BLAS_THREAD,
            "GLIBC_TUNABLES": _KEEP_FREED_MEMORY + (f":{own}" if own else "")}


def python_executable() -> str:
    """The interpreter to start workers with: ``sys.executable``, which is
    Blender's bundled Python inside Blender (4.2 and newer); OSError when it
    is missing or is Blender itself (it would open a second Blender)."""
    exe = sys.executable
    if not exe or not os.path.isfile(exe):
        raise OSError(f"no Python interpreter to start (sys.executable is {exe!r})")
    if os.path.basename(exe).lower().startswith("blender"):
        raise OSError(f"sys.executable is Blender itself ({exe}), not a Python interpreter")
    return exe


def _has_stderr() -> bool:
    """Whether this process has a real stderr for the children to share (a
    Windows GUI program may have none)."""
    try:
        return sys.__stderr__ is not None and sys.__stderr__.fileno() >= 0
    except (OSError, ValueError, AttributeError):
        return False


def _send(stream, obj) -> None:
    pickle.dump(obj, stream, protocol=pickle.HIGHEST_PROTOCOL)
    stream.flush()


def _worker_kind(exe: str) -> tuple:
    """What a worker was started with: a parked worker serves a new pool only
    if the interpreter, the path and the core's sources are still the same
    (an add-on reloaded from changed files gets fresh workers)."""
    from .core_sources import core_digest, core_dir  # here: this file also runs as a script, in the child

    return exe, tuple(sys.path), core_dir(), core_digest()


def _kill(procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:  # pragma: no cover - a kill is not refused
            pass
        for s in (p.stdin, p.stdout):
            try:
                s.close()
            except (OSError, ValueError, AttributeError):
                pass


class _Parked:
    """Idle workers between bakes: (kind, process, parked since), and a
    timer that kills those idle for ``IDLE_SECONDS``."""

    def __init__(self):
        self._lock = threading.Lock()
        self._items = []
        self._timer = None

    def take(self, kind, n: int) -> list:
        """Up to ``n`` live parked workers of this kind (the others are
        killed: nothing could use them again)."""
        got, keep, drop = [], [], []
        with self._lock:
            for item in self._items:
                k, proc, _ = item
                if k != kind or proc.poll() is not None:
                    drop.append(proc)
                elif len(got) < n:
                    got.append(proc)
                else:
                    keep.append(item)
            self._items = keep
        _kill(drop)
        return got

    def put(self, kind, procs) -> None:
        now = time.monotonic()
        with self._lock:
            self._items += [(kind, p, now) for p in procs]
            if self._timer is None and self._items:
                self._schedule(IDLE_SECONDS)

    def _schedule(self, delay: float) -> None:
        self._timer = threading.Timer(delay, self._expire)
        self._timer.daemon = True
        self._timer.name = "penumbra-idle-workers"
        self._timer.start()

    def _expire(self) -> None:
        now = time.monotonic()
        with self._lock:
            old = [p for _, p, since in self._items if now - since >= IDLE_SECONDS]
            self._items = [it for it in self._items if now - it[2] < IDLE_SECONDS]
            self._timer = None
            if self._items:
                self._schedule(max(0.05, min(since for _, _, since in self._items) + IDLE_SECONDS - now))
        _kill(old)

    def release(self) -> None:
        with self._lock:
            items, self._items = self._items, []
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
        _kill([p for _, p, _ in items])

    def pids(self) -> list:
        with self._lock:
            return [p.pid for _, p, _ in self._items]


_parked = _Parked()
atexit.register(_parked.release)  # their input would close anyway; this waits for them


def release_idle_workers() -> None:
    """Kill the parked workers now (the add-on's ``unregister``, tests)."""
    _parked.release()


def parked_worker_pids() -> list:
    """The process ids of the workers parked for the next bake."""
    return _parked.pids()


class ProcessPool:
    """``workers`` child processes baking tasks of one scene payload:
    parked workers of an earlier pool first, fresh ones for the rest."""

    def __init__(self, workers: int, scene_payload: dict):
        if not (isinstance(workers, int) and 1 <= workers <= 64):
            raise ValueError(f"workers must be an integer in [1, 64], got {workers!r}")
        exe = python_executable()
        self.workers = workers
        self.processes = []
        self.reused = 0  # how many of them were parked workers
        self._kind = _worker_kind(exe)
        self._threads = []
        self._state = []  # per worker: "starting", "idle" or "busy" (a task sent, not answered)
        self._park = False  # close(park=True) was called
        self._lock = threading.Lock()
        self._tasks: queue.Queue = queue.Queue()
        self._results: queue.Queue = queue.Queue()
        self._closing = False
        self._boot = pickle.dumps({"sys_path": list(sys.path), "core_dir": self._kind[2]},
                                  protocol=pickle.HIGHEST_PROTOCOL)
        scene = pickle.dumps(("scene", scene_payload), protocol=pickle.HIGHEST_PROTOCOL)  # once, for every child
        # -I: no PYTHON* variables, user site or script folder on the path; -S:
        # no site (its .pth files cost start-up time): the path is the parent's.
        self._command = [exe, "-I", "-S", os.path.abspath(__file__)]
        try:
            parked = _parked.take(self._kind, workers)
            self.reused = len(parked)
            for i in range(workers):
                proc = parked[i] if i < len(parked) else self._start_child()
                self.processes.append(proc)
                self._state.append("starting")
                t = threading.Thread(target=self._feed, args=(i, scene, i < len(parked)), daemon=True,
                                     name=f"penumbra-worker-{i}")
                t.start()
                self._threads.append(t)
        except BaseException:
            self.close()
            raise

    def _start_child(self):
        proc = subprocess.Popen(self._command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=None if _has_stderr() else subprocess.DEVNULL,
                                creationflags=getattr(subprocess, "CREATE_NO_WINDOW", 0),  # Windows: no console
                                env=worker_environment())
        _send_raw(proc, self._boot)
        return proc

    # -- parent side ------------------------------------------------------
    def _hello(self, i: int, scene: bytes, parked: bool):
        """Send worker ``i`` the scene and wait until it has built it. A
        parked worker that died while idle is replaced by a fresh one."""
        proc = self.processes[i]
        try:
            _send_raw(proc, scene)
            return proc, pickle.load(proc.stdout)
        except (OSError, EOFError, pickle.UnpicklingError):
            if not parked or self._closing:
                raise
        _kill([proc])
        with self._lock:
            if self._closing:
                raise EOFError("the pool was closed")
            proc = self.processes[i] = self._start_child()
        _send_raw(proc, scene)
        return proc, pickle.load(proc.stdout)

    def _feed(self, i: int, scene: bytes, parked: bool) -> None:
        """Feeder thread of worker ``i``: the scene once, then task after task."""
        task = None
        proc = self.processes[i]
        try:
            proc, ready = self._hello(i, scene, parked)
            if "error" in ready:
                raise WorkerError(f"Penumbra worker process {proc.pid} could not load the scene: {ready['error']}")
            with self._lock:
                late = self._closing  # closed while this worker started: close() left it to this thread
                self._state[i] = "idle"
            if late:
                self._retire(proc, self._park)
                return
            while True:
                task = self._tasks.get()
                with self._lock:  # no task starts once close() has decided whom to park
                    if task is None or self._closing:
                        return
                    self._state[i] = "busy"
                _send(proc.stdin, ("task", task))
                result = pickle.load(proc.stdout)
                if "error" in result:
                    raise WorkerError(f"Penumbra worker process {proc.pid} failed on chunk {task['index']}: "
                                      f"{result['error']}")
                with self._lock:  # before the result is seen: a close() right after may park this worker
                    self._state[i] = "idle"
                self._results.put(result)
                task = None
        except BaseException as exc:
            if self._closing:
                _kill([proc])  # a busy worker (killed by close) or a starting one that failed
                return
            if not isinstance(exc, WorkerError):
                try:
                    code = proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    code = None
                how = (f"was killed by signal {-code}" if code is not None and code < 0 else
                       f"exited with code {code}" if code is not None else f"stopped answering ({type(exc).__name__})")
                what = f" while baking chunk {task['index']}" if task is not None else " while starting"
                exc = WorkerError(f"Penumbra worker process {proc.pid} {how}{what}; the bake was stopped")
            self._results.put(exc)

    def submit(self, task: dict) -> None:
        """Queue a task for the next free worker (never blocks)."""
        if self._closing:
            raise WorkerError("the worker processes were shut down")
        self._tasks.put(task)

    def poll(self, timeout: float = 0.05) -> list:
        """The results that arrived, waiting up to ``timeout`` seconds for the
        first one; raises WorkerError when a worker failed."""
        out = []
        try:
            item = self._results.get(timeout=timeout)
            while True:
                if isinstance(item, BaseException):
                    self.close()
                    raise item
                out.append(item)
                item = self._results.get_nowait()
        except queue.Empty:
            pass
        return out

    def alive(self) -> list:
        """The child processes still running (parked ones included)."""
        return [p for p in self.processes if p.poll() is None]

    def close(self, park: bool = False) -> None:
        """Kill every child and wait for them: their work is disposable (a
        cancel must stop at once). ``park``: hand the idle ones (none
        baking) to the next pool instead, scene dropped; one still starting
        is parked by its feeder once it is ready. Idempotent."""
        with self._lock:
            if self._closing:
                return
            self._closing, self._park = True, park
            keep = [p for p, st in zip(self.processes, self._state) if park and st == "idle"]
            starting = [p for p, st in zip(self.processes, self._state) if park and st == "starting"]
        kill = [p for p in self.processes if not any(p is k for k in keep + starting)]
        for _ in self._threads:
            self._tasks.put(None)
        for p in kill:
            if p.poll() is None:
                p.kill()
        for t, p in zip(self._threads, self.processes):  # idle feeders take their None; the others' pipes broke
            if not any(p is s for s in starting):
                t.join(timeout=1.0)
        _kill(kill)
        for p in keep:
            self._retire(p, True)

    def _retire(self, proc, park: bool) -> None:
        """Park an idle worker (it drops its scene while it waits), or kill it."""
        if park:
            try:
                _send(proc.stdin, ("release",))
                _parked.put(self._kind, [proc])
                return
            except (OSError, ValueError):
                pass
        _kill([proc])

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.close(park=exc_type is None)

    def __del__(self):
        if not getattr(self, "_closing", True):
            self.close()


def _send_raw(proc, data: bytes) -> None:
    proc.stdin.write(data)
    proc.stdin.flush()


# -- child side -------------------------------------------------------------

def _load_core(core_dir: str):
    """Import ``core_dir`` as the private package and return its ``tasks``."""
    import importlib
    import importlib.util

    spec = importlib.util.spec_from_file_location(_CHILD_PACKAGE, os.path.join(core_dir, "__init__.py"),
                                                  submodule_search_locations=[core_dir])
    module = importlib.util.module_from_spec(spec)
    sys.modules[_CHILD_PACKAGE] = module
    spec.loader.exec_module(module)
    return importlib.import_module(f"{_CHILD_PACKAGE}.parallel.tasks")


def _error(exc: BaseException) -> dict:
    """The one-line reason sent to the parent; the traceback goes to stderr
    (Blender's console, the terminal)."""
    import traceback

    if sys.stderr is not None:
        traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    return {"error": f"{type(exc).__name__}: {exc}"}


def _return_free_memory() -> None:
    """Hand the heap freed by the last scene back to the system (glibc keeps
    it otherwise: a parked worker stayed at its bake's peak)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None).malloc_trim(0)
        except (OSError, AttributeError):  # not glibc (musl has no malloc_trim)
            pass


def _child_main() -> int:
    """Messages in: the boot (path, core folder), then ("scene", payload),
    ("task", task) and ("release",), in any number; out: "ready" per scene
    and a result per task."""
    import gc
    import signal

    # Ctrl+C in a terminal reaches the whole process group; the parent
    # decides (it kills its workers when it stops), so no traceback here.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    inp = sys.stdin.buffer
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # prints go to stderr, never into the message stream
    boot = pickle.load(inp)
    sys.path[:] = boot["sys_path"]
    try:  # numpy and the core load while the parent is still sending the scene
        tasks, failed = _load_core(boot["core_dir"]), None
    except BaseException as exc:
        tasks, failed = None, exc
    payload = None
    while True:
        try:
            message = pickle.load(inp)
        except EOFError:
            return 0
        if message[0] == "scene":
            payload = message[1]
            try:
                if failed is not None:
                    raise failed
                tasks.prepare(payload)
            except BaseException as exc:
                _send(out, _error(exc))
                return 1
            _send(out, {"ready": os.getpid()})
        elif message[0] == "release":  # parked: hold no scene while idle
            payload = None
            tasks.release()
            gc.collect()
            _return_free_memory()
        else:
            task = message[1]
            try:
                result = tasks.run_task(payload, task)
            except Exception as exc:
                result = {"index": task.get("index"), **_error(exc)}
            _send(out, result)


if __name__ == "__main__":
    sys.exit(_child_main())
