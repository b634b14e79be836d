"""Running a bake job in time slices, without any UI.

``ModalBakeDriver`` steps a job (``create_job``: lightmaps or the camera
pass) for up to ``budget`` seconds a tick. The Bake operator ticks it from
a window-manager timer so Blender stays responsive; the headless command,
the Python API and the tests call ``run``. It also keeps which bake is
running in this Blender session, for the panel's progress bar.
"""
from __future__ import annotations

import os
import time

from .camera_job import CameraJob
from .lightmap_job import LightmapJob
from .request import BakeRequest


def create_job(context_or_scene, request: BakeRequest):
    """The job for ``request``: the camera pass when ``request.camera`` is
    set, one tile's partial result when ``request.tile`` is (``tiles.py``),
    else lightmaps. All have the same interface (``job.Job``)."""
    if request.tile:
        from .tiles import TileJob

        return TileJob(context_or_scene, request)
    return (CameraJob if request.camera else LightmapJob)(context_or_scene, request)


class ModalBakeDriver:
    """Runs a bake job (lightmaps or the camera pass) in time slices.

    ``tick()`` steps the job for up to ``budget`` seconds and returns True
    once the bake is complete (then ``outcome`` holds the BakeOutcome:
    ``finish()`` has written the images/files). ``cancel()`` drops the job;
    nothing is written. BakeError from creating, stepping or finishing the
    job propagates to the caller; after an error the job is cancelled.
    """

    def __init__(self, context_or_scene, request: BakeRequest, budget: float = 0.1):
        self.request = request
        self.budget = float(budget)
        self.job = create_job(context_or_scene, request)
        self.outcome = None
        self.cancelled = False
        self.started = time.perf_counter()
        self._steps_done = False

    # -- state -------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def running(self) -> bool:
        return not self.done and not self.cancelled

    @property
    def progress(self) -> float:
        if self.done:
            return 1.0
        return float(getattr(self.job, "progress", 0.0) or 0.0)

    @property
    def eta_seconds(self):
        return getattr(self.job, "eta_seconds", None)

    @property
    def current_object(self) -> str:
        return getattr(self.job, "current_object", "") or ""

    def status_line(self) -> str:
        """e.g. "Penumbra: Floor 42% ETA 3.1s (Esc to cancel)"."""
        return f"Penumbra: {progress_text(self.current_object, self.progress, self.eta_seconds)} (Esc to cancel)"

    # -- work --------------------------------------------------------------
    def tick(self) -> bool:
        if self.done:
            return True
        if self.cancelled:
            raise RuntimeError("tick() after cancel()")
        deadline = time.perf_counter() + self.budget
        try:
            while not self._steps_done:
                self._steps_done = bool(self.job.step())
                if time.perf_counter() >= deadline:
                    break
            if self._steps_done:
                self.outcome = self.job.finish()
                return True
        except BaseException:
            self.cancel()
            raise
        return False

    def run(self, progress=None):
        """Step to the end; ``progress(driver)`` is called after every tick."""
        while not self.tick():
            if progress is not None:
                progress(self)
        return self.outcome

    def cancel(self) -> None:
        if self.cancelled or self.done:
            return
        self.cancelled = True
        self.job.cancel()


def progress_text(obj: str, fraction: float, eta) -> str:
    pct = f"{100.0 * max(0.0, min(1.0, fraction)):.0f}%"
    parts = [p for p in (obj, pct) if p]
    if eta is not None:
        parts.append(f"ETA {eta:.1f}s")
    return " ".join(parts)


def outcome_summary(outcome) -> str:
    """One line for a finished bake: texels, tests per texel, time, output."""
    stats = getattr(outcome, "stats", {}) or {}
    bits = []
    if "texels" in stats:
        bits.append(f"{int(stats['texels'])} texels")
    if "tests_per_texel_mean" in stats:
        bits.append(f"{float(stats['tests_per_texel_mean']):.1f} tests/texel")
    if "seconds_total" in stats:
        bits.append(f"{float(stats['seconds_total']):.2f} s")
    files = list(getattr(outcome, "files", []) or [])
    images = list(getattr(outcome, "images", []) or [])
    if files:
        folders = sorted({os.path.dirname(f) for f in files})
        where = folders[0] if len(folders) == 1 else f"{len(folders)} folders"
        bits.append(f"{len(files)} file{'s' if len(files) != 1 else ''} in {where}")
    if images:
        bits.append(f"images: {', '.join(images)}")
    if not files and not images:
        bits.append("nothing written")
    return ", ".join(bits)


# The bake running in this Blender session (the panel reads it for the
# progress bar); None when idle. The Bake operator sets it.
_running: ModalBakeDriver | None = None


def running_driver() -> ModalBakeDriver | None:
    return _running


def set_running(driver: ModalBakeDriver | None) -> None:
    global _running
    _running = driver
