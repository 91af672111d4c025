#!/usr/bin/env python3
"""Stripe patterns (Knöppel, Crane, Pinkall, Schröder, "Stripe Patterns on
Surfaces", SIGGRAPH 2015) as a road generator for vdpg's planar cases, scored
side by side with vdpg's own streamline plan (issue 15, item 1). An experiment,
not part of vdpg.

    scripts/stripes.py [--vdpg target/release/vdpg] [--work DIR] [--trim] [CASE...]

Needs numpy and scipy (`pip install numpy scipy`). Per case it

1. writes the field with `vdpg convert --case C -o DIR/C.field.json` and plans
   it with `vdpg plan --case C --paths DIR/C.vdpg.json --summary
   DIR/C.vdpg.summary.json -o DIR/C.vdpg.gcode -q`; the plan's layer lattice
   (summary `layout.layer_height`, `layout.layers`; centres at
   origin_z + (k + 1/2)·h, cross-checked against the plan's path Zs) gives
   the layers the stripes are put on;
2. per distinct element layer, on the XY slice refined so the cell is
   <= d_sep/4: the line field (orientations projected onto XY, as the
   sign-free tensor (cos 2θ, sin 2θ) interpolated bilinearly from the solid
   element centres) and its normal n; edge phase ω_ij = (2π/λ)·⟨n̄, x_j − x_i⟩
   with λ = d_sep; the connection-Laplacian energy
   Σ_ij |ψ_j − T_ij ψ_i|² with T_ij = e^{iω} where n_i·n_j ≥ 0 and
   T_ij ψ = e^{−iω} conj(ψ) where the line field's sign flips (Knöppel's
   treatment of line fields; the problem is then real-linear, solved on
   (Re ψ, Im ψ)); ψ is the smallest generalised eigenvector (lumped mass)
   by shift-invert Lanczos (scipy eigsh);
3. the stripes are the iso-lines arg ψ ≡ 0 (mod 2π): per cell the corner
   phases are made sign-consistent along the cell loop and unwrapped; a cell
   whose loop winds (a zero of ψ) or whose loop flips the field's sign (a
   line-field singularity) is left empty; marching squares on the unwrapped
   phase, segments chained through the shared cell edges into polylines,
   simplified (Douglas–Peucker, 0.01 mm), pieces shorter than 1 mm dropped;
   everything lies in solid cells, so no clipping is needed;
   with --trim, road within d_term of another road is cut away (each close
   pair loses the part of the shorter path) and pieces < 1 mm dropped again;
4. writes DIR/C.stripes.json ({"paths": [...], "source": ..., "stripes": {...}})
   with every layer at its centre Z, scores both plans with `vdpg metrics
   --case C --paths F --json`, the continuity figures of scripts/continuity.py
   and the share of in-layer road whose nearest road of another path is
   closer than d_term (0.4 mm; sampled every 0.05 mm, so ±0.025 mm), and
   prints one markdown table per case.
"""
import argparse, json, math, os, statistics, subprocess, sys, time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.spatial import cKDTree

D_SEP = 0.7
D_TERM = 0.4
L_MIN = 1.0
SIMPLIFY = 0.01
SOLID = 0.5
SELF_GAP = 2.0


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def layer_slice(field, iz):
    nx, ny = field["nx"], field["ny"]
    dens = np.asarray(field["densities"], float).reshape(field["nz"], ny, nx)[iz]  # [iy, ix]
    ori = np.asarray(field["orientations"], float).reshape(field["nz"], ny, nx, 3)[iz]
    return dens, ori


def node_field(dens, ori, e, h, sub):
    """Fine grid: nodes (I, J) at (I·h, J·h) in the slice's local frame. Returns
    solid-cell mask [J, I], node normal n [J+1, I+1, 2]."""
    ny, nx = dens.shape
    solid_el = dens >= SOLID
    cell = np.repeat(np.repeat(solid_el, sub, axis=0), sub, axis=1)  # [ny·sub, nx·sub]
    # sign-free tensor per element from the XY projection (weight |xy|²)
    ox, oy = ori[..., 0], ori[..., 1]
    tc, ts = ox * ox - oy * oy, 2 * ox * oy
    w_el = solid_el.astype(float)
    NI, NJ = nx * sub + 1, ny * sub + 1
    gx = np.clip(np.arange(NI) * h / e - 0.5, 0, nx - 1)
    gy = np.clip(np.arange(NJ) * h / e - 0.5, 0, ny - 1)
    i0 = np.minimum(np.floor(gx).astype(int), max(nx - 2, 0))
    j0 = np.minimum(np.floor(gy).astype(int), max(ny - 2, 0))
    fx, fy = gx - i0, gy - j0
    i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
    C = np.zeros((NJ, NI)); S = np.zeros((NJ, NI)); W = np.zeros((NJ, NI))
    for jj, wy in ((j0, 1 - fy), (j1, fy)):
        for ii, wx in ((i0, 1 - fx), (i1, fx)):
            w = wy[:, None] * wx[None, :] * w_el[jj][:, ii]
            C += w * tc[jj][:, ii]; S += w * ts[jj][:, ii]; W += w
    theta = 0.5 * np.arctan2(S, C)  # orientation angle; W = 0 only off the solid
    n = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
    return cell, n


def solve_psi(cell, n, h, lam):
    """Smallest eigenvector of the line-field stripe energy. Returns psi [NJ, NI]
    (complex, 0 off the solid), node mask, lowest eigenvalue."""
    NJ, NI = n.shape[:2]
    node = np.zeros((NJ, NI), bool)
    for dj in (0, 1):
        for di in (0, 1):
            node[dj:NJ - 1 + dj, di:NI - 1 + di] |= cell
    idx = -np.ones((NJ, NI), int)
    idx[node] = np.arange(node.sum())
    N = int(node.sum())
    # edges in at least one solid cell
    hcell = np.zeros((NJ, NI - 1), bool)  # edge (I,J)-(I+1,J)
    hcell[:-1] |= cell; hcell[1:] |= cell
    vcell = np.zeros((NJ - 1, NI), bool)  # edge (I,J)-(I,J+1)
    vcell[:, :-1] |= cell; vcell[:, 1:] |= cell
    k = 2 * np.pi / lam
    rows, cols, vals = [], [], []
    for mask, di, dj in ((hcell, 1, 0), (vcell, 0, 1)):
        J, I = np.nonzero(mask)
        a, b = idx[J, I], idx[J + dj, I + di]
        na, nb = n[J, I], n[J + dj, I + di]
        s = np.where((na * nb).sum(-1) >= 0, 1.0, -1.0)
        navg = 0.5 * (na + s[:, None] * nb)
        om = k * (navg[:, 0] * di * h + navg[:, 1] * dj * h)
        c, sn = np.cos(om), np.sin(om)
        # M maps (Re, Im) of psi_a to the prediction of psi_b:
        # s=+1: e^{i om} psi_a = [[c, -sn], [sn, c]]
        # s=-1: e^{-i om} conj(psi_a) = [[c, -sn], [-sn, -c]]
        m00, m01, m10, m11 = c, -sn, s * sn, s * c
        M = np.stack([np.stack([m00, m01], -1), np.stack([m10, m11], -1)], -2)  # [E,2,2]
        for p in range(2):
            # diagonal blocks
            rows += [2 * a + p, 2 * b + p]; cols += [2 * a + p, 2 * b + p]
            vals += [np.ones(len(a)), np.ones(len(a))]
            for q in range(2):
                rows += [2 * b + p, 2 * a + q]; cols += [2 * a + q, 2 * b + p]
                vals += [-M[:, p, q], -M[:, p, q]]
    A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(2 * N, 2 * N))
    area = np.zeros((NJ, NI))
    for dj in (0, 1):
        for di in (0, 1):
            area[dj:NJ - 1 + dj, di:NI - 1 + di] += cell * (h * h / 4)
    B = sp.diags(np.repeat(area[node], 2)).tocsc()
    # fixed start vector: the lowest eigenvalues can be close, and a random
    # start would give a different (equally good) pattern on every run
    v0 = np.cos(np.arange(2 * N) * 0.618)
    vals_, vecs = sla.eigsh(A, k=2, M=B, sigma=-1e-3 * h * h, which="LM", v0=v0)
    order = np.argsort(vals_)
    vals_, x = vals_[order], vecs[:, order[0]]
    psi = np.zeros((NJ, NI), complex)
    psi[node] = x[0::2] + 1j * x[1::2]
    return psi, node, [float(v) for v in vals_]


def isolines(psi, n, cell, h, offset=0.0):
    """arg psi = offset (mod 2π) iso-lines, chained; offset 0 or π (the only
    levels a sign flip of the line field, which negates the phase, keeps). Returns polylines (list of
    (k,2) arrays, local frame) and counts of skipped cells."""
    NJ, NI = psi.shape
    J, I = np.nonzero(cell)
    cj = [J, J, J + 1, J + 1]
    ci = [I, I + 1, I + 1, I]
    ph = np.stack([np.angle(psi[cj[c], ci[c]]) for c in range(4)], 1)
    nn = np.stack([n[cj[c], ci[c]] for c in range(4)], 1)  # [C,4,2]
    # sign chain along the loop 0-1-2-3-0
    sgn = np.ones((len(J), 4))
    for c in range(1, 4):
        d = (nn[:, c] * nn[:, c - 1]).sum(-1)
        sgn[:, c] = sgn[:, c - 1] * np.where(d >= 0, 1, -1)
    loop = sgn[:, 3] * np.where((nn[:, 3] * nn[:, 0]).sum(-1) >= 0, 1, -1)
    ph = ph * sgn  # conjugation = negated phase
    ph = wrap(ph - offset * sgn)  # level offset: arg psi = offset <=> ph' = 0
    u = np.zeros_like(ph)
    u[:, 0] = ph[:, 0]
    tot = np.zeros(len(J))
    for c in range(1, 4):
        d = wrap(ph[:, c] - ph[:, c - 1])
        u[:, c] = u[:, c - 1] + d
        tot += d
    tot += wrap(ph[:, 0] - ph[:, 3])
    wind = np.rint(tot / (2 * np.pi)).astype(int)
    zero_mag = (np.abs(np.stack([psi[cj[c], ci[c]] for c in range(4)], 1)) == 0).any(1)
    ok = (loop > 0) & (wind == 0) & ~zero_mag
    lo, hi = np.floor(u.min(1) / (2 * np.pi)), np.floor(u.max(1) / (2 * np.pi))
    has = ok & (hi > lo)
    # global edge ids: bottom H(I,J), right V(I+1,J), top H(I,J+1), left V(I,J)
    HN = NJ * (NI - 1)

    def hid(i, j):
        return j * (NI - 1) + i

    def vid(i, j):
        return HN + j * NI + i

    pos = {}
    adj = {}
    for k in np.nonzero(has)[0]:
        i, j = int(I[k]), int(J[k])
        uk = u[k]
        eids = (hid(i, j), vid(i + 1, j), hid(i, j + 1), vid(i, j))
        pts = ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1))
        for m in range(int(lo[k]) + 1, int(hi[k]) + 1):
            L = 2 * np.pi * m
            above = uk >= L
            cr = []
            for c in range(4):
                c2 = (c + 1) % 4
                if above[c] != above[c2]:
                    t = (L - uk[c]) / (uk[c2] - uk[c])
                    e = eids[c]
                    if e not in pos:
                        p0, p1 = pts[c], pts[c2]
                        pos[e] = ((p0[0] + t * (p1[0] - p0[0])) * h, (p0[1] + t * (p1[1] - p0[1])) * h)
                    cr.append((c, e))
            if len(cr) == 2:
                segs = [(cr[0][1], cr[1][1])]
            elif len(cr) == 4:
                # saddle: the centre value says which pair of opposite corners
                # is joined; cut off the other two (edge c joins corners c, c+1)
                if (uk.mean() >= L) == above[0]:
                    segs = [(cr[0][1], cr[1][1]), (cr[2][1], cr[3][1])]  # corners 1, 3 cut off
                else:
                    segs = [(cr[3][1], cr[0][1]), (cr[1][1], cr[2][1])]  # corners 0, 2 cut off
            else:
                continue
            for a, b in segs:
                adj.setdefault(a, []).append(b)
                adj.setdefault(b, []).append(a)
    # chain
    seen = set()
    lines = []

    def walk(start):
        line = [start]
        seen.add(start)
        prev, cur = None, start
        while True:
            nxt = [x for x in adj[cur] if x != prev and x not in seen]
            if not nxt:
                # closed loop back to start?
                if prev is not None and start in adj[cur] and len(line) > 2 and cur != start:
                    line.append(start)
                return line
            prev, cur = cur, nxt[0]
            seen.add(cur)
            line.append(cur)

    for v, nb in adj.items():
        if len(nb) == 1 and v not in seen:
            lines.append(walk(v))
    for v in adj:
        if v not in seen:
            lines.append(walk(v))
    polys = [np.array([pos[e] for e in line]) for line in lines if len(line) >= 2]
    stats = {"cells": int(len(J)), "cells_zero_of_psi": int(((wind != 0) & (loop > 0)).sum()),
             "cells_field_singular": int((loop < 0).sum()),
             "max_degree": max((len(v) for v in adj.values()), default=0)}
    return polys, stats


def simplify(p, tol):
    """Douglas–Peucker."""
    if len(p) < 3:
        return p
    keep = np.zeros(len(p), bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(p) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        d = p[b] - p[a]
        L = np.hypot(*d)
        q = p[a + 1:b] - p[a]
        if L == 0:
            dist = np.hypot(q[:, 0], q[:, 1])
        else:
            dist = np.abs(q[:, 0] * d[1] - q[:, 1] * d[0]) / L
        k = int(np.argmax(dist))
        if dist[k] > tol:
            keep[a + 1 + k] = True
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return p[keep]


def plen(p):
    p = np.asarray(p)
    return float(np.hypot(*np.diff(p[:, :2], axis=0).T).sum()) if len(p) > 1 else 0.0


def resample(paths, step, with_arc=False):
    """Points every <= step along each path (XY), with path ids and the
    length each point stands for."""
    pts, ids, wts, arcs = [], [], [], []
    for k, p in enumerate(paths):
        p = np.asarray(p)[:, :2]
        s0 = 0.0
        for a, b in zip(p[:-1], p[1:]):
            L = math.dist(a, b)
            if L == 0:
                continue
            m = max(1, math.ceil(L / step))
            t = (np.arange(m) + 0.5) / m
            pts.append(a + t[:, None] * (b - a)); ids.append(np.full(m, k)); wts.append(np.full(m, L / m))
            arcs.append(s0 + t * L)
            s0 += L
    if not pts:
        z = np.zeros(0)
        return (np.zeros((0, 2)), np.zeros(0, int), z, z) if with_arc else (np.zeros((0, 2)), np.zeros(0, int), z)
    out = (np.concatenate(pts), np.concatenate(ids), np.concatenate(wts))
    return out + (np.concatenate(arcs),) if with_arc else out


def nearest_other(pts, ids, radius):
    """Distance from each sample to the nearest sample of another path (inf if
    none within radius)."""
    tree = cKDTree(pts)
    out = np.full(len(pts), np.inf)
    kq = 16
    while True:
        d, j = tree.query(pts, k=min(kq, len(pts)), distance_upper_bound=radius)
        d = np.atleast_2d(d); j = np.atleast_2d(j)
        valid = j < len(pts)
        other = valid & (ids[np.where(valid, j, 0)] != ids[:, None])
        dd = np.where(other, d, np.inf).min(1)
        # rows whose k neighbours are all own-path and all valid may hide another path
        full = valid.all(1) & ~other.any(1)
        out = dd
        if not full.any() or kq >= 512 or kq >= len(pts):
            return out
        kq *= 4


def trim_close(paths, dterm, step=0.05):
    """Cut away road closer than dterm to another path (sample pairs within
    dterm + step): of each close pair the
    shorter path loses its samples, and each cut is widened by dterm/2 along
    the path on both sides, so the two pieces of a cut path do not end within
    dterm of each other. Returns the new paths of the layer."""
    pts, ids, _, arc = resample(paths, step, with_arc=True)
    if len(pts) == 0:
        return paths
    lens = np.array([plen(p) for p in paths])
    tree = cKDTree(pts)
    bad = np.zeros(len(pts), bool)
    # samples step apart stand for segments: pairs within dterm + step, so
    # the segments left are at least dterm apart
    for a, b in tree.query_pairs(dterm + step, output_type="ndarray"):
        if ids[a] == ids[b]:
            continue
        la, lb = lens[ids[a]], lens[ids[b]]
        if la < lb or (la == lb and ids[a] < ids[b]):
            bad[a] = True
        else:
            bad[b] = True
    out = []
    start = 0
    for k, p in enumerate(paths):
        n = int((ids == k).sum())
        sl = slice(start, start + n)
        start += n
        sp_, sa, sb = pts[sl], arc[sl], bad[sl]
        if not sb.any():
            out.append(np.asarray(p)); continue
        ba = sa[sb]  # sorted: arc grows along the path
        j = np.searchsorted(ba, sa)
        near = np.minimum(np.abs(sa - ba[np.clip(j - 1, 0, len(ba) - 1)]),
                          np.abs(sa - ba[np.clip(j, 0, len(ba) - 1)]))
        keep = near >= dterm / 2
        run = []
        for q, kp in zip(sp_, keep):
            if kp:
                run.append(q)
            elif run:
                out.append(np.array(run)); run = []
        if run:
            out.append(np.array(run))
    return [simplify(p, SIMPLIFY) for p in out if plen(p) >= L_MIN]


def plan_vdpg(vdpg, work, case):
    """vdpg's own plan of the case, its wall time and the layer centres."""
    fpath = os.path.join(work, case + ".field.json")
    subprocess.run([vdpg, "convert", "--case", case, "-o", fpath], check=True, capture_output=True)
    field = json.load(open(fpath))
    vpaths = os.path.join(work, case + ".vdpg.json")
    vsum = os.path.join(work, case + ".vdpg.summary.json")
    t0 = time.time()
    subprocess.run([vdpg, "plan", "--case", case, "--paths", vpaths, "--summary", vsum,
                    "-o", os.path.join(work, case + ".vdpg.gcode"), "-q"], check=True, capture_output=True)
    wall = time.time() - t0
    summ = json.load(open(vsum))
    lay = summ["layout"]
    if lay.get("kind") != "layered":
        sys.exit(f"{case}: vdpg planned it as {lay.get('kind')!r}, not layered; stripes need layers")
    hl, nl = lay["layer_height"], lay["layers"]
    oz = field["origin"][2]
    zs = [oz + (k + 0.5) * hl for k in range(nl)]
    vz = sorted({round(p[0][2], 6) for p in json.load(open(vpaths))["paths"] if p})
    if len(vz) != len(zs) or any(abs(a - b) > 1e-6 for a, b in zip(zs, vz)):
        sys.exit(f"{case}: layer centres {zs} do not match the plan's path Zs {vz}")
    return field, zs, hl, vpaths, wall, summ.get("plan_seconds")


def make_stripes(field, zs, lam, trim, stagger):
    """Stripe roads on every layer. Returns {variant: (paths, seconds)} with
    variant "raw" and, with trim, "trim"; and per element layer stats. With
    stagger, layer k takes the iso-lines arg psi = k·π (mod 2π): every other
    layer half a spacing over, as vdpg's lattice puts its roads."""
    e = field["element_size"]
    ox, oy, oz = field["origin"]
    sub = math.ceil(e / (min(lam, D_SEP) / 4))
    h = e / sub
    solved, cache, stats = {}, {}, {}
    t_raw = t_trim = 0.0
    keys = []
    for k, z in enumerate(zs):
        iz = min(int((z - oz) // e), field["nz"] - 1)
        key = (iz, k % 2 if stagger else 0)
        keys.append(key)
        if key in cache:
            continue
        t0 = time.time()
        if iz not in solved:
            dens, ori = layer_slice(field, iz)
            cell, n = node_field(dens, ori, e, h, sub)
            ts = time.time()
            psi, node, ev = solve_psi(cell, n, h, lam)
            stats[iz] = {"eigenvalues": ev, "unknowns": int(2 * node.sum()), "cell": h,
                         "solve_seconds": round(time.time() - ts, 2)}
            solved[iz] = (cell, n, psi)
        cell, n, psi = solved[iz]
        polys, st = isolines(psi, n, cell, h, np.pi * key[1])
        stats[iz][f"isolines_offset_{key[1]}pi"] = st
        polys = [simplify(p, SIMPLIFY) for p in polys]
        polys = [p for p in polys if plen(p) >= L_MIN]
        t_raw += time.time() - t0
        t1 = time.time()
        trimmed = trim_close(polys, D_TERM) if trim else None
        t_trim += time.time() - t1
        cache[key] = (polys, trimmed)
    out = {"raw": ([], t_raw)}
    if trim:
        out["trim"] = ([], t_raw + t_trim)
    for z, key in zip(zs, keys):
        for v, j in (("raw", 0), ("trim", 1)):
            if v in out:
                out[v][0].extend([[float(x + ox), float(y + oy), float(z)] for x, y in p]
                                 for p in cache[key][j])
    return out, stats, h, sub


def write_paths(path, paths, meta):
    with open(path, "w") as f:
        f.write('{"paths":[\n')
        f.write(",\n".join(json.dumps(p) for p in paths))
        f.write("\n],\n")
        f.write(",\n".join(f"{json.dumps(k)}: {json.dumps(v)}" for k, v in meta.items()) + "}\n")


def score(vdpg, case, paths_file):
    r = subprocess.run([vdpg, "metrics", "--case", case, "--paths", paths_file, "--json"],
                       check=True, capture_output=True, text=True)
    m = json.loads(r.stdout)
    m = m.get("metrics", m)
    paths = [p for p in json.load(open(paths_file))["paths"] if len(p) > 1]
    lengths = [sum(math.dist(a, b) for a, b in zip(p, p[1:])) for p in paths]
    total = sum(lengths)
    share = lambda cap: sum(l for l in lengths if l < cap) / total
    # in-layer spacing to another path, length-weighted
    close_len = 0.0
    bylayer = {}
    for k, p in enumerate(paths):
        bylayer.setdefault(round(p[0][2], 6), []).append(p)
    self_len = 0.0
    for z, ps in bylayer.items():
        pts, ids, w, arc = resample(ps, 0.05, with_arc=True)
        d = nearest_other(pts, ids, D_SEP)
        close_len += float(w[d < D_TERM].sum())
        # a path coming back within d_term of itself (a hairpin), more than
        # SELF_GAP along the path away: what "another path" cannot see
        pr = cKDTree(pts).query_pairs(D_TERM, output_type="ndarray")
        plens = np.array([plen(p) for p in ps])
        closed = np.array([math.dist(p[0][:2], p[-1][:2]) < 1e-9 for p in ps])
        gap = np.abs(arc[pr[:, 0]] - arc[pr[:, 1]])
        ring = closed[ids[pr[:, 0]]]
        gap = np.where(ring, np.minimum(gap, plens[ids[pr[:, 0]]] - gap), gap)  # closed loop: either way round
        same = (ids[pr[:, 0]] == ids[pr[:, 1]]) & (gap > SELF_GAP)
        mark = np.zeros(len(pts), bool)
        mark[pr[same].ravel()] = True
        self_len += float(w[mark & ~(d < D_TERM)].sum())
    return {
        "paths": len(paths), "total": total, "starts_per_m": len(paths) / (total / 1000),
        "median": statistics.median(lengths), "lt5": share(5), "lt20": share(20),
        "close": close_len / total, "self": self_len / total, "m": m,
    }


def fmt(v, spec, scale=1.0, suffix=""):
    return "—" if v is None else f"{v * scale:{spec}}{suffix}"


def table(case, cols):
    rows = [
        ("paths", lambda s: f"{s['paths']}"),
        ("road length (mm)", lambda s: f"{s['total']:.0f}"),
        ("coverage", lambda s: fmt(s["m"].get("coverage"), ".2f", 100, " %")),
        ("overlap", lambda s: fmt(s["m"].get("overlap"), ".2f", 100, " %")),
        ("over-deposition", lambda s: fmt(s["m"].get("over_deposition"), "+.2f", 100, " %")),
        ("outside solid / solid", lambda s: fmt(s["m"]["outside_solid_volume"] / s["m"]["solid_volume"], ".1f", 100, " %")),
        ("min spacing (mm)", lambda s: fmt(s["m"].get("min_spacing"), ".3f")),
        ("p1 spacing (mm)", lambda s: fmt(s["m"].get("p1_spacing"), ".3f")),
        (f"in-layer road < {D_TERM} mm from another path", lambda s: f"{s['close'] * 100:.2f} %"),
        (f"... more, < {D_TERM} mm from its own path > {SELF_GAP:g} mm along it", lambda s: f"{s['self'] * 100:.2f} %"),
        ("alignment error (deg)", lambda s: fmt(s["m"].get("alignment_error_deg"), ".2f")),
        ("starts / m", lambda s: f"{s['starts_per_m']:.1f}"),
        ("median length (mm)", lambda s: f"{s['median']:.1f}"),
        ("road in paths < 5 mm", lambda s: f"{s['lt5'] * 100:.1f} %"),
        ("road in paths < 20 mm", lambda s: f"{s['lt20'] * 100:.1f} %"),
        ("generator wall time (s)", lambda s: s["wall"]),
    ]
    print(f"\n### {case}\n")
    print("| figure | " + " | ".join(name for name, _ in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for label, f in rows:
        print(f"| {label} | " + " | ".join(f(s) for _, s in cols) + " |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vdpg", default="target/release/vdpg")
    ap.add_argument("--work", default="/tmp/vdpg-stripes")
    ap.add_argument("--lambda", dest="lams", type=float, action="append",
                    help=f"stripe spacing in mm (repeatable; default d_sep = {D_SEP})")
    ap.add_argument("--trim", action="store_true", help=f"also score stripes trimmed to d_term = {D_TERM}")
    ap.add_argument("--no-stagger", action="store_true",
                    help="the same iso-lines on every layer (default: every other layer takes arg psi = π)")
    ap.add_argument("cases", nargs="*", default=["mbb", "mbb-beam", "mbb-plate"])
    a = ap.parse_args()
    lams = a.lams or [D_SEP]
    if any(not (0.05 <= l <= 10) for l in lams):
        sys.exit("--lambda must lie in [0.05, 10] mm")
    vdpg = os.path.abspath(a.vdpg)
    os.makedirs(a.work, exist_ok=True)
    for case in a.cases:
        field, zs, hl, vpath, vwall, vplan_s = plan_vdpg(vdpg, a.work, case)
        s = score(vdpg, case, vpath)
        s["wall"] = f"{vwall:.1f} (plan {vplan_s:.1f})"
        cols = [("vdpg plan", s)]
        for lam in lams:
            out, stats, h, sub = make_stripes(field, zs, lam, a.trim, not a.no_stagger)
            for iz, st in stats.items():
                print(f"{case} λ={lam} element layer {iz}: {st}", file=sys.stderr)
            for v, (paths, secs) in out.items():
                name = f"{case}.stripes-{lam:g}" + ("" if a.no_stagger else "-stagger") + ("-trim" if v == "trim" else "") + ".json"
                fpath = os.path.join(a.work, name)
                write_paths(fpath, paths, {
                    "source": f"case {case}", "generator": "scripts/stripes.py",
                    "stripes": {"lambda": lam, "cell": h, "subdivision": sub, "simplify": SIMPLIFY,
                                "l_min": L_MIN, "stagger": not a.no_stagger, "trim_d_term": D_TERM if v == "trim" else None,
                                "layer_height": hl, "layers": len(zs), "seconds": secs,
                                "per_element_layer": {str(k): x for k, x in stats.items()}}})
                s = score(vdpg, case, fpath)
                s["wall"] = f"{secs:.1f}"
                cols.append((f"stripes λ={lam:g}" + ("" if a.no_stagger else ", staggered")
                             + (f", trimmed to {D_TERM}" if v == "trim" else ""), s))
        table(case, cols)
        sys.stdout.flush()


if __name__ == "__main__":
    main()
