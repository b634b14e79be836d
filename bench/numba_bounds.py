"""Measurement only: the occluder bounds' walk and triangle tests as one numba kernel.

Not shipped and not a dependency: ``bench/profile_bake.py --numba`` installs
it (numba must be importable, e.g. ``pip install --target DIR numba`` and
``PYTHONPATH=DIR``) to measure what a compiled kernel would buy.

``meets`` answers, for each frustum, what ``OccluderBounds._meets(fr,
*_walk(fr, ...))`` answers -- the same box walk (``box_maybe``), bounding
spheres (``spheres_maybe``) and complete separating-axis test
(``triangle_meets``, with the tiles' apex reach of ``_apex_reach``), the
same arithmetic one frustum at a time, depth first with an early exit at
the first triangle met -- from the ``_Frusta`` arrays numpy computed.
Whether the answers are the same is checked on the whole bake (the digest
``profile_bake.py`` prints), not assumed.
"""
import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _reach(i, ax, ay, az, f0, ball, has_box, apex_c, apex_h, apex_frame, off):
    """(lo, hi) of the apex on the axis (``_Frusta._apex_reach``)."""
    lo, hi = f0 - ball, f0 + ball
    if has_box:
        c = ax * apex_c[i, 0] + ay * apex_c[i, 1] + az * apex_c[i, 2] - off
        reach = 0.0
        for k in range(3):
            reach += abs(apex_frame[i, k, 0] * ax + apex_frame[i, k, 1] * ay + apex_frame[i, k, 2] * az) * apex_h[i, k]
        lo, hi = max(lo, c - reach), min(hi, c + reach)
    return lo, hi


@njit(cache=True, nogil=True)
def _tri_meets(i, t, nrm, slab_lo, slab_hi, side, top, verts, edges, scale, r, K, has_box, apex_c, apex_h,
               apex_frame):
    tc0 = t[0, 0] * nrm[i, 0] + t[0, 1] * nrm[i, 1] + t[0, 2] * nrm[i, 2]
    tc1 = t[1, 0] * nrm[i, 0] + t[1, 1] * nrm[i, 1] + t[1, 2] * nrm[i, 2]
    tc2 = t[2, 0] * nrm[i, 0] + t[2, 1] * nrm[i, 1] + t[2, 2] * nrm[i, 2]
    if max(tc0, tc1, tc2) < slab_lo[i] or min(tc0, tc1, tc2) > slab_hi[i]:
        return False
    ins0 = tc0 >= slab_lo[i] and tc0 <= slab_hi[i]
    ins1 = tc1 >= slab_lo[i] and tc1 <= slab_hi[i]
    ins2 = tc2 >= slab_lo[i] and tc2 <= slab_hi[i]
    all0 = True
    all1 = True
    all2 = True
    out_side = False
    for k in range(K):
        b0 = t[0, 0] * side[i, k, 0] + t[0, 1] * side[i, k, 1] + t[0, 2] * side[i, k, 2] <= top[i, k]
        b1 = t[1, 0] * side[i, k, 0] + t[1, 1] * side[i, k, 1] + t[1, 2] * side[i, k, 2] <= top[i, k]
        b2 = t[2, 0] * side[i, k, 0] + t[2, 1] * side[i, k, 1] + t[2, 2] * side[i, k, 2] <= top[i, k]
        all0 &= b0
        all1 &= b1
        all2 &= b2
        if not (b0 or b1 or b2):
            out_side = True
    if (all0 and ins0) or (all1 and ins1) or (all2 and ins2):
        return True
    if out_side:
        return False
    # The triangle's plane.
    e1x, e1y, e1z = t[1, 0] - t[0, 0], t[1, 1] - t[0, 1], t[1, 2] - t[0, 2]
    e2x, e2y, e2z = t[2, 0] - t[0, 0], t[2, 1] - t[0, 1], t[2, 2] - t[0, 2]
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    off = t[0, 0] * nx + t[0, 1] * ny + t[0, 2] * nz
    tn_len = np.sqrt(nx * nx + ny * ny + nz * nz)
    eps = 1e-9 * tn_len * scale[i]
    ball = r[i] * tn_len
    d0 = verts[i, 0, 0] * nx + verts[i, 0, 1] * ny + verts[i, 0, 2] * nz - off
    dmin, dmax = _reach(i, nx, ny, nz, d0, ball, has_box, apex_c, apex_h, apex_frame, off)
    for v in range(1, K + 1):
        dv = verts[i, v, 0] * nx + verts[i, v, 1] * ny + verts[i, v, 2] * nz - off
        dmin = min(dmin, dv)
        dmax = max(dmax, dv)
    if dmin > eps or dmax < -eps:
        return False
    # Edge x edge axes.
    for j in range(3):
        jn = (j + 1) % 3
        tx, ty, tz = t[jn, 0] - t[j, 0], t[jn, 1] - t[j, 1], t[jn, 2] - t[j, 2]
        for e in range(2 * K):
            ex, ey, ez = edges[i, e, 0], edges[i, e, 1], edges[i, e, 2]
            ax = ey * tz - ez * ty
            ay = ez * tx - ex * tz
            az = ex * ty - ey * tx
            ax_len = np.sqrt(ax * ax + ay * ay + az * az)
            eps = 1e-9 * ax_len * scale[i]
            ball = r[i] * ax_len
            f0 = ax * verts[i, 0, 0] + ay * verts[i, 0, 1] + az * verts[i, 0, 2]
            fmin, fmax = _reach(i, ax, ay, az, f0, ball, has_box, apex_c, apex_h, apex_frame, 0.0)
            for v in range(1, K + 1):
                fv = ax * verts[i, v, 0] + ay * verts[i, v, 1] + az * verts[i, v, 2]
                fmax = max(fmax, fv)
                fmin = min(fmin, fv)
            p0 = ax * t[0, 0] + ay * t[0, 1] + az * t[0, 2]
            p1 = ax * t[1, 0] + ay * t[1, 1] + az * t[1, 2]
            p2 = ax * t[2, 0] + ay * t[2, 1] + az * t[2, 2]
            if fmax < min(p0, p1, p2) - eps or max(p0, p1, p2) < fmin - eps:
                return False
    return True


@njit(cache=True, nogil=True)
def meets(idx, flo, fhi, nrm, nrm_len, slab_lo, slab_hi, side, side_len, top, verts, edges, scale, r,
          has_box, apex_c, apex_h, apex_frame, node_lo, node_hi, node_child, node_count, leaf_base, leaf_centre,
          leaf_radius, leaf_corners, leaf_n):
    """out[m] for frusta idx[m]: does an occluder triangle meet it? Nodes: every level's boxes, root first
    (node 0); node_child[n] the first child's node id (-1: a leaf, leaf id n - leaf_base)."""
    K = side.shape[1]
    out = np.zeros(idx.size, np.bool_)
    stack = np.empty(128, np.int64)  # depth first: at most (levels x children) entries
    for m in range(idx.size):
        i = idx[m]
        stack[0] = 0
        sp = 1
        hit = False
        while sp > 0 and not hit:
            sp -= 1
            n = stack[sp]
            # box_maybe
            if (flo[i, 0] > node_hi[n, 0] or fhi[i, 0] < node_lo[n, 0] or flo[i, 1] > node_hi[n, 1]
                    or fhi[i, 1] < node_lo[n, 1] or flo[i, 2] > node_hi[n, 2] or fhi[i, 2] < node_lo[n, 2]):
                continue
            cx = 0.5 * (node_lo[n, 0] + node_hi[n, 0])
            cy = 0.5 * (node_lo[n, 1] + node_hi[n, 1])
            cz = 0.5 * (node_lo[n, 2] + node_hi[n, 2])
            hx = 0.5 * (node_hi[n, 0] - node_lo[n, 0])
            hy = 0.5 * (node_hi[n, 1] - node_lo[n, 1])
            hz = 0.5 * (node_hi[n, 2] - node_lo[n, 2])
            bc = cx * nrm[i, 0] + cy * nrm[i, 1] + cz * nrm[i, 2]
            br = hx * abs(nrm[i, 0]) + hy * abs(nrm[i, 1]) + hz * abs(nrm[i, 2])
            if bc + br < slab_lo[i] or bc - br > slab_hi[i]:
                continue
            sep = False
            for k in range(K):
                bmin = (side[i, k, 0] * cx + side[i, k, 1] * cy + side[i, k, 2] * cz
                        - (abs(side[i, k, 0]) * hx + abs(side[i, k, 1]) * hy + abs(side[i, k, 2]) * hz))
                if bmin > top[i, k]:
                    sep = True
                    break
            if sep:
                continue
            c = node_child[n]
            if c >= 0:
                for q in range(node_count[n]):
                    stack[sp] = c + q
                    sp += 1
                continue
            leaf = n - leaf_base
            for s in range(leaf_n[leaf]):
                sx, sy, sz = leaf_centre[leaf, s, 0], leaf_centre[leaf, s, 1], leaf_centre[leaf, s, 2]
                rad = leaf_radius[leaf, s]
                bc = sx * nrm[i, 0] + sy * nrm[i, 1] + sz * nrm[i, 2]
                br = rad * nrm_len[i]
                if bc + br < slab_lo[i] or bc - br > slab_hi[i]:
                    continue
                far = False
                for k in range(K):
                    d = sx * side[i, k, 0] + sy * side[i, k, 1] + sz * side[i, k, 2] - rad * side_len[i, k]
                    if d > top[i, k]:
                        far = True
                        break
                if far:
                    continue
                if _tri_meets(i, leaf_corners[leaf, s], nrm, slab_lo, slab_hi, side, top, verts, edges, scale, r, K,
                              has_box, apex_c, apex_h, apex_frame):
                    hit = True
                    break
        out[m] = hit
    return out


def flatten_levels(ob):
    """(node_lo, node_hi, node_child, node_count, leaf_base) of ob.levels, root first."""
    offs = np.cumsum([0] + [len(lv[0]) for lv in ob.levels])
    lo = np.concatenate([lv[0] for lv in ob.levels])
    hi = np.concatenate([lv[1] for lv in ob.levels])
    child = np.full(len(lo), -1, np.int64)
    count = np.zeros(len(lo), np.int64)
    for d, (_, _, cs, cc) in enumerate(ob.levels):
        if cs is not None:
            child[offs[d]:offs[d + 1]] = offs[d + 1] + cs
            count[offs[d]:offs[d + 1]] = cc
    return lo, hi, child, count, int(offs[-2])


def install(obm):
    """Make ``OccluderBounds`` answer its triangle-level tests with the kernel."""
    OB = obm.OccluderBounds
    frustum_maybe, walk = OB.frustum_maybe, OB._walk

    def tree(self):
        if not hasattr(self, "_nb_tree"):
            lo, hi, child, count, base = flatten_levels(self)
            c = np.ascontiguousarray
            self._nb_tree = (c(lo), c(hi), child, count, base, c(self.leaf_centre), c(self.leaf_radius),
                             c(self.leaf_corners), self.leaf_real.sum(axis=1).astype(np.int64))
        return self._nb_tree

    class _All:  # stands for "every frustum" where frustum_maybe / tiles_maybe pass _walk's pairs on
        def __init__(self, pi):
            self.pi, self.size = pi, len(pi)

    def kernel_walk(self, fr, pi):
        return _All(pi), None

    def kernel_meets(self, fr, pi, bi):
        c = np.ascontiguousarray
        n = len(fr.r)
        box = fr.apex_h is not None
        z3, z33 = np.zeros((n, 3)), np.zeros((n, 3, 3))
        res = meets(pi.pi, c(fr.lo), c(fr.hi), c(fr.nrm), c(fr.nrm_len), c(fr.slab_lo), c(fr.slab_hi),
                    c(fr.side), c(fr.side_len), c(fr.top), c(fr.verts), c(fr.edges), c(fr.scale), c(fr.r), box,
                    c(fr.apex_c) if box else z3, c(fr.apex_h) if box else z3, c(fr.apex_frame) if box else z33,
                    *tree(self))
        out = np.zeros(n, bool)
        out[pi.pi] = res
        return out

    def boxes_or_kernel(self, points, polygons, triangles=True):
        if triangles:
            return frustum_maybe(self, points, polygons, True)
        OB._walk = walk  # the boxes alone: numpy's walk
        try:
            return frustum_maybe(self, points, polygons, False)
        finally:
            OB._walk = kernel_walk

    OB._walk, OB._meets, OB.frustum_maybe = kernel_walk, kernel_meets, boxes_or_kernel
