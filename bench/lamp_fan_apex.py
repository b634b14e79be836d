"""Section 4.1's diagonal choice on a lamp's k-gon: the fixed fan (apex at vertex 0) against a fan whose apex is
chosen per point from the vertex visibilities.

    .venv/bin/python bench/lamp_fan_apex.py

An experiment, not the product's path. "minority": the apex is the middle
vertex of the run of vertices whose visibility is the minority, so every
fan diagonal to the other run has differing ends (Section 4.1's rule 1:
RSB, one outline point each) instead of the fixed fan's equal-ended TDF
diagonals. Points are grouped by apex and each group runs
``polygon_source.light_domains`` on its renumbered polygons (TDF's
coherence holds within a group, not across an apex change). The finer-RSB
rows (eps 0.03, 0.02, same 16-gon) show what the extra tests buy when spent
on the fixed fan instead. Errors: penumbra points (visible fraction in
(0.01, 0.99)), relative to the largest unshadowed value, against the dense
quadrature (``dev/soft_light_reference.cone_reference``, 64 x 128);
``max_depth`` 0 (no repair layer) so only the visible-domain polygon is
compared.
"""
from __future__ import annotations

import math

import lamp_scenes as ls
import numpy as np
from _common import penumbra  # noqa: F401  (loads the package)

from penumbra.core import soft_lights as sl
from penumbra.core.integrate.lambert import form_factor
from penumbra.core.settings import Settings
from penumbra.core.sources.polygon_source import light_domains, light_layout, vertex_visibility
from penumbra.core.visibility.embree import EmbreeVisibility
from penumbra.dev.analytic_visibility import SphereOccluders
from penumbra.dev.procedural_scenes import merge
from penumbra.dev.soft_light_reference import cone_reference


def shade(light, pts, nrm, q, prev, vis, st, mode):
    """(shadowed (N,), tests (N,)) of the lamp with a 16-gon, fan apex by ``mode``."""
    u = sl.unshadowed_soft(pts, nrm, light)
    idx = np.flatnonzero(u.active)
    k = 16
    polys = sl._polygons(light, pts, u, idx, k)
    P = sl._PointPolygons(polys, (np.arange(k),))
    vv, vt = vertex_visibility(P, vis, pts[idx], np.ones((idx.size, 1), bool))
    apex = np.zeros(idx.size, np.int64)
    if mode == "minority":
        nvis = vv.sum(axis=1)
        minority = nvis * 2 <= k  # True: the visible vertices are the minority
        # middle vertex of the minority run (runs are contiguous for one shadow edge)
        for i in np.flatnonzero((nvis > 0) & (nvis < k)):
            m = vv[i] == minority[i]
            j = np.flatnonzero(m)
            # contiguous run on the ring: start where m turns on
            start = np.flatnonzero(m & ~np.roll(m, 1))
            s0 = start[0] if start.size else j[0]
            run = [(s0 + t) % k for t in range(k) if m[(s0 + t) % k]][: m.sum()]
            apex[i] = run[len(run) // 2]
    frac = np.ones(idx.size)
    tests = vt.copy()
    pos = np.full(len(pts), -1)
    pos[idx] = np.arange(idx.size)
    for a in np.unique(apex):
        g = np.flatnonzero(apex == a)
        gp = np.full(idx.size, -1)
        gp[g] = np.arange(g.size)
        pp = prev[idx[g]]
        sub_prev = np.where(pp >= 0, pos[np.maximum(pp, 0)], -1)
        sub_prev = np.where(sub_prev >= 0, gp[np.maximum(sub_prev, 0)], -1)
        order = (np.arange(k) + a) % k
        PG = sl._PointPolygons(polys[g][:, order], (np.arange(k),))
        ld = light_domains(PG, light_layout(PG), vis, pts[idx[g]], np.ones((g.size, 1), bool), q[idx[g]], sub_prev,
                           st, vertex_vis=vv[g][:, order])
        fv = np.zeros(g.size)
        np.add.at(fv, ld.pair_point, ld.domains.form_factor(pts[idx[g]][ld.pair_point], nrm[idx[g]][ld.pair_point]))
        fp = form_factor(pts[idx[g]], nrm[idx[g]], polys[g], np.full(g.size, k))
        frac[g] = np.clip(fv / fp, 0, 1)
        tests[g] += ld.tests
    out = u.value[:, 0].copy() * 0
    out[idx] = u.value[idx, 0] * frac
    t = np.zeros(len(pts))
    t[idx] = tests
    return out, t


def main():
    cases = []
    verts, tris = merge(ls.chair())
    cases.append(("sun 8 deg over a chair", ls.SCENES["sun over a chair"][0](), EmbreeVisibility(verts, tris),
                  ls.floor_rows(40, 0.9)))
    cases.append(("soft point r 0.3 over a sphere", sl.SphereLight("p", [0, 0, 1.0], 0.3, [1, 1, 1]),
                  SphereOccluders(np.array([[0.0, 0.0, 0.5]]), np.array([0.2])), ls.floor_rows(40, 0.9)))
    cases.append(("sun 20 deg over a sphere", sl.SunLight("s", [0.3, 0, -1.0], math.radians(20), [3, 3, 3], ls.BOUNDS),
                  SphereOccluders(np.array([[0.0, 0.0, 0.5]]), np.array([0.2])), ls.floor_rows(40, 0.9)))
    for name, light, vis, (pts, nrm, q, prev) in cases:
        ru, rs = cone_reference(pts, nrm, light, vis, 64, 128)
        sh, un = rs[:, 0], ru[:, 0]
        v = np.where(un > 0, sh / np.where(un > 0, un, 1), 0)
        pen = (v > 0.01) & (v < 0.99)
        for preset, eps in (("paper", 0.05), ("paper", 0.03), ("paper", 0.02), ("standard", 0.05), ("standard", 0.03)):
            st = Settings.preset(preset, max_depth=0, epsilon=eps)
            for mode in (("fixed", "minority") if eps == 0.05 else ("fixed",)):
                val, t = shade(light, pts, nrm, q, prev, vis, st, mode)
                e = (val - sh)[pen] / un.max()
                print(f"{name:32s} {preset:8s} eps {eps} {mode:8s} penumbra pts {pen.sum():4d}  "
                      f"RMS {np.sqrt((e ** 2).mean()):.5f} "
                      f"max {np.abs(e).max():.4f}  tests/penumbra pt {t[pen].mean():.1f}", flush=True)


if __name__ == "__main__":
    main()
