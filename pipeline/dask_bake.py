"""A job's chunks on a Dask cluster (``request.dask``): the job's pool is a
``core/parallel/dask_pool.DaskPool`` instead of local worker processes.

The job connects while planning, before any work, so an unreachable
scheduler, a missing ``distributed`` or mismatched workers are a BakeError
with nothing written; the job then runs as with local workers (its bands'
chunks are submitted as tasks, progress moves as they finish, ``cancel``
cancels the futures) and writes every file itself.
"""
from __future__ import annotations

from .validation import BakeError


def connect(job, vertices, triangles):
    """The connected ``DaskPool`` of ``job`` (``request.dask``)."""
    from ..core.parallel import tasks
    from ..core.parallel.dask_pool import DaskPool, DaskUnavailable
    from ..core.visibility.embree import EmbreeVisibility

    if not isinstance(job.visibility, EmbreeVisibility):
        raise BakeError(f"baking on Dask needs the Embree ray tracer (a Dask worker has no Blender to build "
                        f"{job.backend_name}); choose the embree backend, or bake locally by leaving out --dask")
    bounds = None if job.occluder_bounds is None else job.occluder_bounds.params
    payload = tasks.scene_payload(vertices, triangles, job.lights, job.settings, "embree",
                                  job.visibility.segment_epsilon, bounds)
    try:
        pool = DaskPool(job.request.dask, payload)
    except DaskUnavailable as exc:
        raise BakeError(str(exc)) from None
    job.warnings.extend(pool.warnings)
    return pool
