"""Worker processes that bake ``tasks`` chunks on every core.

Threads gain little here: the per-light pipeline is mostly small-array
numpy code that holds the GIL. So chunks go to child processes, each a
fresh ``sys.executable`` (Blender's bundled Python inside Blender, the venv's
Python headless) started with ``-I -S`` (isolated: no environment
variables, no user site, not this folder on its path, no site module)
running this very file. The
child gets the parent's ``sys.path`` (where the extension's wheels such as
embreex are) and loads ``core/`` by file path under a private package name,
so it never imports bpy or the add-on's ``__init__``; then it receives the
scene payload once, builds the backend, and answers tasks until its input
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
"""
from __future__ import annotations

import os
import pickle
import queue
import subprocess
import sys
import threading

_CHILD_PACKAGE = "_penumbra_worker_core"  # private: never the add-on's own name
# Each worker is one core's worth of work: BLAS thread pools in every worker
# oversubscribe the cores (measured: the Fig. 7 floor at 512 x 512, two
# workers 2.31 s with numpy's default threads, 2.02 s with one each).
ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
_START_TIMEOUT = 120.0  # seconds a child may take to import numpy and build the scene


class WorkerError(RuntimeError):
    """A worker process failed (died, or raised while baking)."""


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


class ProcessPool:
    """``workers`` child processes baking tasks of one scene payload."""

    def __init__(self, workers: int, scene_payload: dict):
        if not (isinstance(workers, int) and 1 <= workers <= 64):
            raise ValueError(f"workers must be an integer in [1, 64], got {workers!r}")
        self.workers = workers
        self.processes = []
        self._threads = []
        self._tasks: queue.Queue = queue.Queue()
        self._results: queue.Queue = queue.Queue()
        self._closing = False
        boot = pickle.dumps({"sys_path": list(sys.path),
                             "core_dir": os.path.dirname(os.path.dirname(os.path.abspath(__file__)))},
                            protocol=pickle.HIGHEST_PROTOCOL)
        payload = pickle.dumps(scene_payload, protocol=pickle.HIGHEST_PROTOCOL)  # once, for every child
        flags = getattr(subprocess, "CREATE_NO_WINDOW", 0)  # Windows: no console window pops up
        # -I: no PYTHON* variables, user site or script folder on the path; -S:
        # no site (its .pth files cost start-up time): the path is the parent's.
        command = [python_executable(), "-I", "-S", os.path.abspath(__file__)]
        try:
            for i in range(workers):
                proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=None if _has_stderr() else subprocess.DEVNULL, creationflags=flags,
                                        env={**os.environ, **ONE_BLAS_THREAD})
                self.processes.append(proc)
                t = threading.Thread(target=self._feed, args=(proc, boot + payload), daemon=True,
                                     name=f"penumbra-worker-{i}")
                t.start()
                self._threads.append(t)
        except BaseException:
            self.close()
            raise

    # -- parent side ------------------------------------------------------
    def _feed(self, proc, hello: bytes) -> None:
        """Feeder thread of one child: the payload once, then task after task."""
        task = None
        try:
            proc.stdin.write(hello)
            proc.stdin.flush()
            ready = pickle.load(proc.stdout)
            if "error" in ready:
                raise WorkerError(f"Penumbra worker process {proc.pid} could not load the scene: {ready['error']}")
            while True:
                task = self._tasks.get()
                if task is None:
                    return
                _send(proc.stdin, task)
                result = pickle.load(proc.stdout)
                if "error" in result:
                    raise WorkerError(f"Penumbra worker process {proc.pid} failed on chunk {task['index']}: "
                                      f"{result['error']}")
                self._results.put(result)
                task = None
        except BaseException as exc:
            if self._closing:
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
        """The child processes still running."""
        return [p for p in self.processes if p.poll() is None]

    def close(self) -> None:
        """Kill every child and wait for them: their work is disposable (a
        cancel must stop at once); idempotent."""
        self._closing = True
        for _ in self._threads:
            self._tasks.put(None)
        for p in self.processes:
            if p.poll() is None:
                p.kill()
        for p in self.processes:
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - a kill is not refused
                pass
        for t in self._threads:  # their pipes broke with the children: they return
            t.join(timeout=1.0)
        for p in self.processes:
            for s in (p.stdin, p.stdout):
                try:
                    s.close()
                except (OSError, ValueError):
                    pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        if not getattr(self, "_closing", True):
            self.close()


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


def _child_main() -> int:
    import signal

    # Ctrl+C in a terminal reaches the whole process group; the parent
    # decides (it kills its workers when it stops), so no traceback here.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    inp = sys.stdin.buffer
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # prints go to stderr, never into the message stream
    boot = pickle.load(inp)
    sys.path[:] = boot["sys_path"]
    payload = pickle.load(inp)
    try:
        tasks = _load_core(boot["core_dir"])
        tasks.prepare(payload)
    except BaseException as exc:
        _send(out, _error(exc))
        return 1
    _send(out, {"ready": os.getpid()})
    while True:
        try:
            task = pickle.load(inp)
        except EOFError:
            return 0
        try:
            result = tasks.run_task(payload, task)
        except Exception as exc:
            result = {"index": task.get("index"), **_error(exc)}
        _send(out, result)


if __name__ == "__main__":
    sys.exit(_child_main())
