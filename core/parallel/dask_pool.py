"""Chunk tasks baked on a Dask cluster: the ``process_pool`` interface over
``distributed``.

A ``DaskPool`` has what ``point_baker.PointBaker`` uses of a pool --
``workers``, ``submit(task)``, ``poll(timeout)`` (finished results, any
order; the baker re-orders them by ``index``), ``close()`` -- so a bake on a
cluster runs the same ``tasks.run_task`` on the same plain data as one on
local cores, and gives the same bytes (given the same numpy and embreex
builds on the workers, which ``connect`` checks).

How the core reaches a worker: the client zips its own ``core/`` folder as a
package named after a digest of its files (``_penumbra_core_<digest>``) and
sends it as ``Client.upload_file`` does (a scheduler and a worker plugin,
registered once per core version): every worker -- also one that joins or
restarts later -- gets it on its path. Tasks then refer to ``_penumbra_core_<digest>.parallel.tasks.run_task``
by name. Workers therefore need only ``pip install distributed numpy
embreex`` (no Blender, no add-on), and two clients with different versions
of the add-on can share a cluster: their cores have different names.

The scene payload (occluder triangles, lights, settings) is scattered once
to every worker (``broadcast=True``); each task carries only its points.
A worker that is lost has its tasks rescheduled by Dask on the others (the
payload is on every worker already); the bake fails only when Dask gives a
task up (``distributed.scheduler.allowed-failures``). ``local:N`` starts a
scheduler and N single-threaded ``dask worker`` processes on this machine
(``LocalProcesses``), and stops them with the pool.

``distributed`` is imported only here, only when a pool is made: the add-on
and the core run without it.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import queue
import sys
import tempfile
import threading
import zipfile

from .core_sources import core_digest, core_dir, core_files
from .process_pool import ONE_BLAS_THREAD, WorkerError

CONNECT_TIMEOUT = 10.0  # seconds to reach the scheduler before giving up
WORKER_WAIT = 30.0  # seconds to wait for the first worker of a cluster that has none yet
START_TIMEOUT = 120.0  # seconds for a local scheduler and its workers to come up on a loaded machine
INSTALL_HINT = ("install distributed into the Python that runs Penumbra "
                "(Blender: <blender>/<version>/python/bin/python -m pip install distributed)")
LOCAL_HINT = "bake locally by leaving out --dask"


class DaskUnavailable(WorkerError):
    """No Dask cluster to bake on: no ``distributed``, a bad address, an
    unreachable scheduler, no workers or mismatched workers. Raised while
    connecting, before any task runs (so before anything is written)."""


def parse_address(address: str):
    """("local", N) for ``local:N``, else ("remote", address); ValueError
    with the accepted forms for anything else."""
    text = str(address or "").strip()
    if text.lower().startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or not 1 <= int(n) <= 64:
            raise ValueError(f"'local:N' needs a worker count N in 1..64, got {address!r}")
        return "local", int(n)
    if "://" not in text:
        text = f"tcp://{text}"
    scheme, rest = text.split("://", 1)
    host, _, port = rest.rpartition(":")
    if scheme not in ("tcp", "tls", "ws", "wss", "inproc") or not host or not port.isdigit():
        raise ValueError(f"a Dask address is tcp://HOST:PORT (for example tcp://10.0.0.5:8786) "
                         f"or local:N, got {address!r}")
    return "remote", text


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise DaskUnavailable(f"baking on Dask needs the 'distributed' package ({exc}); {INSTALL_HINT}, "
                              f"or {LOCAL_HINT}") from None
    return distributed


# -- the core as a package a worker can import --------------------------------

def core_package_name(root: str | None = None) -> str:
    """``_penumbra_core_<digest>``: the name the core travels under, a digest
    of its sources so different versions never collide on a worker."""
    return f"_penumbra_core_{core_digest(root)[:16]}"


def write_core_zip(folder: str, root: str | None = None) -> tuple:
    """(zip path, package name): ``core/`` zipped as that package (sources
    only, so it imports on any platform and Python the core supports)."""
    root = root or core_dir()
    name = core_package_name(root)
    path = os.path.join(folder, f"{name}.zip")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for f in core_files(root):
            z.write(f, f"{name}/{os.path.relpath(f, root).replace(os.sep, '/')}")
    return path, name


def load_core_as(name: str, root: str | None = None):
    """Import ``core/`` in this process under ``name`` (the client refers to
    its functions by that name, so they pickle as references a worker
    resolves from the uploaded zip)."""
    if name in sys.modules:
        return sys.modules[name]
    root = root or core_dir()
    spec = importlib.util.spec_from_file_location(name, os.path.join(root, "__init__.py"),
                                                  submodule_search_locations=[root])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def environment() -> dict:
    """The versions that decide a bake's bits, on whichever machine runs it
    (``connect`` compares the workers' to the client's)."""
    import platform

    import numpy

    try:
        import embreex
        embree = getattr(embreex, "__version__", None)
        if embree is None:
            from importlib.metadata import version
            embree = version("embreex")
    except Exception as exc:  # noqa: BLE001 - reported, not raised: the worker says what it lacks
        embree = f"missing ({type(exc).__name__})"
    return {"numpy": numpy.__version__, "embreex": embree, "machine": platform.machine()}


def simd_features() -> list:
    """The SIMD code paths numpy's dispatcher takes on this CPU (its compiled
    targets the CPU supports): machines that differ here may round a few
    functions (exp, sin, ...) differently in the last bit."""
    try:
        try:
            from numpy._core import _multiarray_umath as m
        except ImportError:  # numpy 1.x
            from numpy.core import _multiarray_umath as m
        features = m.__cpu_features__
        return sorted(t for t in m.__cpu_dispatch__ if features.get(t))
    except Exception:  # noqa: BLE001 - a numpy without the dispatcher's tables: nothing to compare
        return []


# -- local:N ------------------------------------------------------------------

class LocalProcesses:
    """A scheduler and ``n`` single-threaded workers on 127.0.0.1, each a
    ``python -m distributed.cli.dask_*`` child of this process (the
    interpreter ``process_pool`` starts: Blender's bundled Python inside
    Blender), with this process's ``sys.path``. Not ``LocalCluster``: its
    worker processes are started by multiprocessing's "spawn", which
    re-imports the caller's ``__main__`` (a script, Blender's) in every
    worker. Logs go to a file in a private folder, removed on ``close``."""

    def __init__(self, n: int):
        import json
        import subprocess
        import time

        from .process_pool import python_executable

        self.n = n
        self.processes = []
        self.folder = tempfile.mkdtemp(prefix="penumbra-dask-local-")
        self._log = open(os.path.join(self.folder, "cluster.log"), "wb")
        try:
            exe = python_executable()
        except OSError as exc:
            self.close()
            raise DaskUnavailable(f"cannot start a local Dask cluster: {exc}; {LOCAL_HINT}") from None
        env = {**os.environ, **ONE_BLAS_THREAD}  # each worker process is one core's worth of work
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        flags = getattr(subprocess, "CREATE_NO_WINDOW", 0)
        info = os.path.join(self.folder, "scheduler.json")

        def start(*args):
            self.processes.append(subprocess.Popen([exe, "-m", *args], env=env, stdin=subprocess.DEVNULL,
                                                   stdout=self._log, stderr=self._log, creationflags=flags))

        try:
            start("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                  "--scheduler-file", info)
            deadline = time.monotonic() + START_TIMEOUT
            self.address = None
            while self.address is None:  # the scheduler writes its address once it listens
                if self.processes[0].poll() is not None or time.monotonic() > deadline:
                    raise DaskUnavailable(f"cannot start a local Dask scheduler{self.log_tail()}; {LOCAL_HINT}")
                try:
                    with open(info) as f:
                        self.address = json.load(f)["address"]
                except (OSError, ValueError, KeyError):  # not there yet, or half written
                    time.sleep(0.05)
            for i in range(n):
                start("distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny",
                      "--no-dashboard", "--name", f"penumbra-local-{i}", "--death-timeout", "30",
                      "--local-directory", self.folder)
        except BaseException:
            self.close()
            raise

    def log_tail(self) -> str:
        try:
            self._log.flush()
            with open(self._log.name, "rb") as f:
                lines = f.read().decode("utf-8", "replace").strip().splitlines()
        except (OSError, ValueError):
            return ""
        errors = [l for l in lines if "Error" in l or "error" in l] or lines
        return f" ({errors[-1].strip()})" if errors else ""

    def close(self) -> None:
        import shutil
        import subprocess

        for p in self.processes:
            if p.poll() is None:
                p.kill()
        for p in self.processes:
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - a kill is not refused
                pass
        self.processes = []
        try:
            self._log.close()
        except (OSError, AttributeError):
            pass
        shutil.rmtree(self.folder, ignore_errors=True)


# -- the pool -----------------------------------------------------------------

class DaskPool:
    """Tasks of one scene payload on a Dask cluster (the module docstring)."""

    def __init__(self, address: str, scene_payload: dict, connect_timeout: float = CONNECT_TIMEOUT):
        try:
            self.kind, target = parse_address(address)
        except ValueError as exc:
            raise DaskUnavailable(str(exc)) from None
        self.address = address
        self.warnings = []  # for the bake's warnings
        self.cluster = None
        self.client = None
        self._closing = False
        self._lock = threading.Lock()
        self._pending = {}  # key -> future not yet returned by poll
        self._finished: queue.Queue = queue.Queue()  # futures done, in the order they finished
        self._count = 0
        distributed = _import_distributed()
        self._distributed = distributed
        try:
            self._connect(distributed, target, connect_timeout)
            self._upload_core()
            self._check_workers()
            # In a list: a dict would be scattered value by value.
            self._payload = self.client.scatter([scene_payload], broadcast=True, hash=False)[0]
            self._tag = str(scene_payload.get("key", "scene"))[:12]
        except BaseException:
            self.close()
            raise

    def _connect(self, distributed, target, timeout) -> None:
        if self.kind == "local":
            self.cluster = LocalProcesses(target)
            target = self.cluster.address
        try:
            self.client = distributed.Client(target, timeout=timeout, set_as_default=False)
        except Exception as exc:  # OSError / TimeoutError, worded by distributed
            raise DaskUnavailable(f"cannot reach the Dask scheduler at {self.address}: "
                                  f"{type(exc).__name__}: {exc}; {LOCAL_HINT}") from None
        wanted = self.cluster.n if self.cluster is not None else 1
        wait = START_TIMEOUT if self.cluster is not None else WORKER_WAIT
        try:
            self.client.wait_for_workers(wanted, timeout=wait)
        except Exception:
            if self.cluster is not None:
                raise DaskUnavailable(f"the local Dask workers did not start within {wait:g} s"
                                      f"{self.cluster.log_tail()}; {LOCAL_HINT}") from None
            raise DaskUnavailable(f"the Dask scheduler at {self.address} has no workers after {wait:g} s "
                                  f"(start some with: dask worker {self.address} --nthreads 1); "
                                  f"{LOCAL_HINT}") from None

    def _upload_core(self) -> None:
        with tempfile.TemporaryDirectory(prefix="penumbra-dask-") as tmp:
            path, name = write_core_zip(tmp)
            self._core = load_core_as(name)
            try:
                from distributed.diagnostics.plugin import SchedulerUploadFile, UploadFile

                # What Client.upload_file does, under the package's own name and
                # idempotent: a cluster keeps one copy per core version however
                # many bakes it serves, and a worker that joins later gets it once
                # (several copies would be unpacked at once, racing each other).
                for kind in (SchedulerUploadFile, UploadFile):
                    plugin = kind(path, load=True)
                    plugin.idempotent = True
                    self.client.register_plugin(plugin, name=name)
            except Exception as exc:
                raise DaskUnavailable(f"cannot send Penumbra's core to the Dask workers at {self.address}: "
                                      f"{type(exc).__name__}: {exc}") from None
        self._run_task = importlib.import_module(f"{name}.parallel.tasks").run_task

    def _check_workers(self) -> None:
        """Refuse workers whose numpy or embreex differ from this process's:
        their floating-point results (hence the bytes) could differ."""
        here = environment()
        remote_env = importlib.import_module(f"{self._core.__name__}.parallel.dask_pool").environment
        try:
            theirs = self.client.run(remote_env)
        except Exception as exc:
            raise DaskUnavailable(f"the Dask workers at {self.address} cannot load Penumbra's core "
                                  f"({type(exc).__name__}: {exc}); each needs: pip install distributed "
                                  f"numpy=={here['numpy']} embreex=={here['embreex']}") from None
        for worker, env in sorted(theirs.items()):
            diff = [f"{k} {env.get(k)} (here {v})" for k, v in here.items() if env.get(k) != v]
            if diff:
                raise DaskUnavailable(f"Dask worker {worker} has {', '.join(diff)}: its results could differ "
                                      f"from a local bake; install numpy=={here['numpy']} "
                                      f"embreex=={here['embreex']} on it, or {LOCAL_HINT}")
        simd = importlib.import_module(f"{self._core.__name__}.parallel.dask_pool").simd_features
        ours = simd_features()
        other = sorted(w for w, f in self.client.run(simd).items() if f != ours)
        if other:  # a warning, not a refusal: mixed CPU generations are common in a cluster
            shown = ", ".join(other[:3]) + (" ..." if len(other) > 3 else "")
            self.warnings.append(f"{len(other)} Dask worker(s) ({shown}) run numpy's SIMD code for another CPU "
                                 "than this machine: a few texels may differ in the last bit from a local bake")
        self.workers = max(1, sum(self.client.nthreads().values()))

    def submit(self, task: dict) -> None:
        """Queue a task on the cluster (never blocks)."""
        if self._closing:
            raise WorkerError("the Dask pool was closed")
        with self._lock:
            self._count += 1
            key = f"penumbra-{self._tag}-{self._count}-chunk-{task['index']}"
        future = self.client.submit(self._run_task, self._payload, task, key=key, pure=False)
        with self._lock:
            self._pending[future.key] = future
        # Called from the client's thread when the task is done (or failed):
        # poll only reads this queue, so the caller never blocks on Dask.
        future.add_done_callback(self._finished.put)

    def poll(self, timeout: float = 0.05) -> list:
        """The results that finished (any order), waiting up to ``timeout``
        seconds for the first; WorkerError when Dask gave a task up."""
        done = []
        try:
            done.append(self._finished.get(timeout=timeout))
            while True:
                done.append(self._finished.get_nowait())
        except queue.Empty:
            pass
        if not done or self._closing:
            return []
        # A result held by a worker that died before it was gathered is
        # "lost" (or "pending" again): the scheduler computes it anew, so
        # wait for it again rather than call it a failure.
        again = [f for f in done if f.status in ("lost", "pending")]
        for f in again:
            f.add_done_callback(self._finished.put)
        done = [f for f in done if f.status not in ("lost", "pending")]
        if not done:
            return []
        failed = [f for f in done if f.status != "finished"]
        if failed:
            f = failed[0]
            try:
                exc = f.exception(timeout=5)
            except BaseException as e:  # noqa: BLE001 - a cancelled future raises here
                exc = e
            self.close()
            raise WorkerError(f"a Dask task ({f.key}) failed: {type(exc).__name__}: {exc}; the bake was stopped")
        results = self.client.gather(done)
        with self._lock:
            for f in done:
                self._pending.pop(f.key, None)
        return list(results)

    def alive(self) -> list:
        """The workers the scheduler knows now (addresses)."""
        if self.client is None or self._closing:
            return []
        return sorted(self.client.scheduler_info().get("workers", {}))

    def close(self, park: bool = False) -> None:
        """Cancel every queued task and disconnect (a local cluster is shut
        down); idempotent. ``park`` is the local pool's (a cluster's workers
        outlive a bake anyway): nothing is kept here."""
        self._closing = True
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        with self._lock:
            pending, self._pending = list(self._pending.values()), {}
        if client is not None:
            try:
                if pending:
                    client.cancel(pending, force=True)
            except Exception:  # noqa: BLE001 - the scheduler may be gone already
                pass
            try:
                client.close(timeout=5)
            except Exception:  # noqa: BLE001
                pass
        if cluster is not None:
            cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        if not getattr(self, "_closing", True):
            self.close()
