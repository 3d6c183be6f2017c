"""Reproduce the three figures of the paper (docs/paper.md) with measured numbers.

Fig. 1  Isomap, LLE and HLLE on a swiss roll with a square hole, against
        hlle-uv.  scikit-learn provides Isomap, LLE, ``method='hessian'`` and
        ``method='ltsa'``; a Donoho-Grimes HLLE (three Hessian columns per
        neighbourhood) is written here, because scikit-learn's 'hessian'
        keeps all k - 3 columns of the full QR and so computes LTSA.
Fig. 2  A partition-based map (cut along a curve, Floater's mean-value map
        onto a circle) against hlle-uv's cut-free map, checker-textured, on
        the face scan face_17k.obj.
Fig. 3  A surface with seven holes (the paper's car: here the bent strip of
        :func:`hlle_uv.synthetic.bent_strip_with_holes`): its map and its
        texture.

Writes docs/images/paper/fig{1,2,3}_*.png and docs/images/paper/numbers.json.
Needs the ``bench`` extra (scikit-learn, matplotlib).  Run from the repo root::

    .venv/bin/python benchmarks/paper_figures.py
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from PIL import Image, ImageDraw
from scipy.sparse import csgraph
from scipy.sparse.linalg import spsolve

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hlle_uv import formats as io
from hlle_uv import synthetic, unwrap
from hlle_uv.formats.texture import checker_texture
from hlle_uv.geometry import topology
from hlle_uv.metrics.distortion import distortion_metrics
from hlle_uv.pictures.render import preview
from hlle_uv.pictures.uvplot import _font, uv_plot

OUT = REPO / "docs" / "images" / "paper"
OPEN = REPO.parent / "shared" / "meshes" / "open"
#: The figure's face (closest in size to the paper's 824-vertex face), and
#: further scans measured the same way for the table.
FACE = OPEN / "maxplanck_2k.obj"
MORE_FACES = (OPEN / "face_17k.obj", OPEN / "maxplanck_18k.obj")


# ------------------------------------------------------------------ helpers


def affine_residual(x, y):
    """Relative RMS error of the best affine map x -> y.

    HLLE and LTSA whiten their output, so they are only defined up to an
    affine map; the error is RMS(A x + b - y) / RMS(y - mean y).
    """
    xa = np.column_stack([x, np.ones(len(x))])
    coef, *_ = np.linalg.lstsq(xa, y, rcond=None)
    r = xa @ coef - y
    return float(np.sqrt((r**2).sum(axis=1).mean() / ((y - y.mean(0)) ** 2).sum(axis=1).mean()))


def similarity_residual(x, y):
    """Relative RMS error of the best similarity (rotation, reflection, scale)."""
    a, b = x - x.mean(0), y - y.mean(0)
    u, s, vt = np.linalg.svd(a.T @ b)
    rot = u @ vt
    scale = s.sum() / (a**2).sum()
    r = a @ rot * scale - b
    return float(np.sqrt((r**2).sum(axis=1).mean() / (b**2).sum(axis=1).mean()))


def label(img, text, size=18):
    font = _font(size)
    out = Image.new("RGB", (img.width, img.height + int(1.7 * size)), (255, 255, 255))
    out.paste(img, (0, int(1.7 * size)))
    ImageDraw.Draw(out).text((8, int(0.85 * size)), text, fill=(15, 15, 15), font=font, anchor="lm")
    return out


def row(images, gap=10):
    h = max(i.height for i in images)
    out = Image.new("RGB", (sum(i.width for i in images) + gap * (len(images) - 1), h), (255, 255, 255))
    x = 0
    for i in images:
        out.paste(i, (x, 0))
        x += i.width + gap
    return out


def save(img, name, *, palette=True):
    """PNG, with a 256-colour palette unless ``palette=False``.

    A palette halves the files; Fig. 3 keeps full colour because its
    picture texture is a smooth gradient that a palette posterizes.
    """
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / name
    tmp = path.with_suffix(".tmp.png")
    img = img.convert("RGB")
    if palette:
        img = img.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    img.save(tmp, optimize=True)
    tmp.replace(path)
    return path


# -------------------------------------------------------------------- Fig. 1


def roll_square_with_hole(n, seed=0):
    """Swiss roll whose flat domain is a square with a central square hole.

    Returns
    -------
    vertices (n, 3), faces (m, 3), uv_true (n, 2)
    """
    scale = synthetic._roll_scale()
    side = synthetic._ROLL_LENGTH * scale
    hole = side / 3.0
    uv, faces = synthetic._rect_domain(side, side, n, 0.2, seed,
                                       rect_holes=[(hole, hole, 2 * hole, 2 * hole)])
    s = uv[:, 0] / scale
    t = synthetic._spiral_parameter(synthetic._spiral_arclength(synthetic._ROLL_T0) + s)
    vertices = scale * np.stack([t * np.cos(t), side / scale - uv[:, 1] / scale, t * np.sin(t)], axis=1)
    return vertices, faces, uv


def donoho_grimes_hlle(x, k, d=2):
    """Hessian LLE as in Donoho & Grimes (2003): d(d+1)/2 Hessian columns.

    Batched over all points: local tangent coordinates from an SVD of each
    centred neighbourhood, the design matrix [1, t, t_i t_j], its reduced QR,
    and the last d(d+1)/2 columns as the local Hessian estimator.
    """
    from sklearn.neighbors import NearestNeighbors

    n = len(x)
    nbr = NearestNeighbors(n_neighbors=k + 1).fit(x).kneighbors(x, return_distance=False)[:, 1:]
    nb = x[nbr] - x[nbr].mean(axis=1, keepdims=True)  # (n, k, D)
    u, _, _ = np.linalg.svd(nb, full_matrices=False)
    t = u[:, :, :d]
    quad = [t[:, :, i] * t[:, :, j] for i in range(d) for j in range(i, d)]
    design = np.concatenate([np.ones((n, k, 1)), t, np.stack(quad, axis=2)], axis=2)
    q, _ = np.linalg.qr(design)  # reduced: (n, k, 1 + d + dp)
    w = q[:, :, 1 + d:]  # the dp Hessian columns only
    block = np.einsum("nip,njp->nij", w, w)
    rows = np.repeat(nbr, k, axis=1).reshape(-1)
    cols = np.tile(nbr, (1, k)).reshape(-1)
    h = sp.csr_matrix((block.reshape(-1), (rows, cols)), shape=(n, n)).toarray()
    evals, evecs = np.linalg.eigh(h)
    return evecs[:, 1:1 + d], evals[:3]


def fig1(numbers):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.manifold import Isomap, LocallyLinearEmbedding

    # 3,000 points: with fewer, a 12-neighbourhood spans the gap between two
    # turns of this (tall) roll and every point-cloud method short-circuits.
    v, f, truth = roll_square_with_hole(n=3000, seed=1)
    k = 12
    runs = {}
    t0 = time.perf_counter()
    runs["Isomap (k=10)"] = Isomap(n_neighbors=10, n_components=2).fit_transform(v)
    runs["LLE (k=12)"] = LocallyLinearEmbedding(n_neighbors=k, n_components=2, method="standard",
                                                random_state=0).fit_transform(v)
    runs["scikit-learn 'hessian' (k=12)"] = LocallyLinearEmbedding(
        n_neighbors=k, n_components=2, method="hessian", eigen_solver="dense").fit_transform(v)
    ltsa = LocallyLinearEmbedding(n_neighbors=k, n_components=2, method="ltsa",
                                  eigen_solver="dense").fit_transform(v)
    runs["scikit-learn 'ltsa' (k=12)"] = ltsa
    runs["Donoho-Grimes HLLE (k=12)"], _ = donoho_grimes_hlle(v, k)
    t1 = time.perf_counter()
    result = unwrap(v, f, name="roll")
    runs["hlle-uv (mesh)"] = result.uv
    seconds = time.perf_counter() - t1
    out = {}
    for name, emb in runs.items():
        out[name] = {"affine_residual": affine_residual(emb, truth),
                     "similarity_residual": similarity_residual(emb, truth)}
    out["hlle-uv (mesh)"].update({k2: result.metrics[k2] for k2 in ("stretch_l2", "flipped")},
                                 seconds=round(seconds, 2))
    out["hessian_vs_ltsa_affine_residual"] = affine_residual(
        runs["scikit-learn 'hessian' (k=12)"], ltsa)
    out["n_points"] = len(v)
    out["sklearn_seconds"] = round(t1 - t0, 2)
    numbers["fig1"] = out

    panels = [("truth: square minus square", truth)] + list(runs.items())
    fig, axes = plt.subplots(2, 4, figsize=(13, 6.6))
    ax3 = fig.add_subplot(2, 4, 1, projection="3d")
    axes[0, 0].remove()
    ax3.scatter(v[:, 0], v[:, 1], v[:, 2], c=truth[:, 0], s=3, cmap="viridis")
    ax3.set_title(f"input: {len(v):,} points on the roll", fontsize=9)
    ax3.set_axis_off()
    for ax, (name, emb) in zip(axes.ravel()[1:], panels):
        ax.scatter(emb[:, 0], emb[:, 1], c=truth[:, 0], s=3, cmap="viridis")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xticks([])
        ax.set_yticks([])
        sub = "" if name.startswith("truth") else \
            f"\naffine err {out[name]['affine_residual']:.3f}, similarity err {out[name]['similarity_residual']:.3f}"
        ax.set_title(name + sub, fontsize=8.5)
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = OUT / "fig1.tmp.png"
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    img = Image.open(tmp).convert("RGB")
    tmp.unlink()
    return save(img, "fig1_embeddings.png")


# -------------------------------------------------------------------- Fig. 2


def cut_mesh(faces, n_vertices, cut_edges):
    """Cut a mesh open along edges: vertices on the cut are duplicated.

    Face corners around a vertex are joined across every edge that is
    neither a boundary nor cut; each connected group of corners becomes one
    vertex of the cut mesh.

    Returns
    -------
    new_faces (m, 3), origin (n', ) index of the original vertex of each new one
    """
    m = len(faces)
    a = faces.reshape(-1)
    b = faces[:, [1, 2, 0]].reshape(-1)
    key = a * n_vertices + b
    order = np.argsort(key)
    twin_key = b * n_vertices + a
    pos = np.searchsorted(key[order], twin_key)
    pos = np.minimum(pos, len(key) - 1)
    has_twin = key[order][pos] == twin_key
    twin = order[pos]
    ce = np.sort(np.asarray(cut_edges), axis=1)
    cut_keys = set((ce[:, 0] * n_vertices + ce[:, 1]).tolist())
    und = np.minimum(a, b) * n_vertices + np.maximum(a, b)
    is_cut = np.isin(und, np.array(sorted(cut_keys)))
    join = has_twin & ~is_cut
    h = np.nonzero(join)[0]
    g = twin[h]
    fh, ch = h // 3, h % 3
    fg, cg = g // 3, g % 3
    # Half-edge h = (a, b) at corner ch of face fh; its twin (b, a) starts
    # at corner cg of face fg, so a sits at corner (cg + 1) % 3 there.
    src = np.concatenate([fh * 3 + ch, fh * 3 + (ch + 1) % 3])
    dst = np.concatenate([fg * 3 + (cg + 1) % 3, fg * 3 + cg])
    graph = sp.coo_matrix((np.ones(len(src)), (src, dst)), shape=(3 * m, 3 * m))
    _, comp = csgraph.connected_components(graph, directed=False)
    _, new_id = np.unique(comp, return_inverse=True)
    origin = np.zeros(new_id.max() + 1, dtype=np.int64)
    origin[new_id] = a
    return new_id.reshape(m, 3), origin


def mean_value_map(vertices, faces):
    """Floater's mean-value coordinates map of a disk, boundary on a circle.

    Weights w_ij = (tan(a/2) + tan(b/2)) / |x_i - x_j| with a, b the angles
    at i of the two triangles beside edge ij (no cotangents: always
    positive, so the map is a bijection onto the convex circle).
    """
    n = len(vertices)
    p = vertices[faces]
    rows, cols, vals = [], [], []
    for c in range(3):
        i, j, k = c, (c + 1) % 3, (c + 2) % 3
        eij = p[:, j] - p[:, i]
        eik = p[:, k] - p[:, i]
        lij = np.linalg.norm(eij, axis=1)
        lik = np.linalg.norm(eik, axis=1)
        cosang = np.clip(np.einsum("fd,fd->f", eij, eik) / (lij * lik), -1, 1)
        half = np.tan(0.5 * np.arccos(cosang))
        rows += [faces[:, i], faces[:, i]]
        cols += [faces[:, j], faces[:, k]]
        vals += [half / lij, half / lik]
    w = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    loop = max(topology.boundary_loops(faces), key=len)
    seg = np.linalg.norm(vertices[np.roll(loop, -1)] - vertices[loop], axis=1)
    theta = 2 * np.pi * np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
    fixed = np.zeros(n, dtype=bool)
    fixed[loop] = True
    uv = np.zeros((n, 2))
    uv[loop] = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    lap = sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w
    free = ~fixed
    rhs = -lap[free][:, fixed] @ uv[fixed]
    a_ff = lap[free][:, free].tocsc()
    uv[free] = np.column_stack([spsolve(a_ff, rhs[:, 0]), spsolve(a_ff, rhs[:, 1])])
    return 0.5 + 0.48 * uv


def partition_vs_ours(path):
    """Partition + Floater against hlle-uv on one scan: maps and numbers."""
    mesh = io.load_mesh(path)
    v, f = mesh.vertices, mesh.faces
    n = len(v)
    # The cut: shortest path from the boundary to the surface point closest
    # to the centre of the boundary loop (the middle of the face).
    loop = topology.boundary_loops(f)[0]
    centre = v[loop].mean(axis=0)
    tip = int(np.argmin(np.linalg.norm(v - centre, axis=1)))
    graph = topology.edge_length_graph(v, f)
    dist, pred = csgraph.dijkstra(graph, indices=tip, return_predecessors=True)
    start = int(loop[np.argmin(dist[loop])])
    walk = [start]
    while walk[-1] != tip:
        walk.append(int(pred[walk[-1]]))
    cut = np.stack([walk[:-1], walk[1:]], axis=1)
    cf, origin = cut_mesh(f, n, cut)
    cv = v[origin]
    t = time.perf_counter()
    uv_part = mean_value_map(cv, cf)
    t_part = time.perf_counter() - t
    m_part = distortion_metrics(cv, cf, uv_part)
    # The partition map as per-corner UVs on the original mesh.
    corner = uv_part[cf]
    # Seam gap: distance in UV between the two copies of each cut vertex.
    dup = np.bincount(origin, minlength=n) > 1
    first = np.full(n, -1)
    last = np.full(n, -1)
    order = np.argsort(origin, kind="stable")
    so = origin[order]
    head = np.r_[True, so[1:] != so[:-1]]
    tail = np.r_[so[1:] != so[:-1], True]
    first[so[head]] = order[head]
    last[so[tail]] = order[tail]
    gap = np.linalg.norm(uv_part[first[dup]] - uv_part[last[dup]], axis=1)

    t = time.perf_counter()
    result = unwrap(v, f, name=path.name)
    t_ours = time.perf_counter() - t
    m_ours = result.metrics
    facts = {
        "mesh": path.name, "vertices": int(n), "faces": len(f),
        "cut_edges": len(cut), "cut_vertices_duplicated": int(dup.sum()),
        "partition": {k: m_part[k] for k in ("stretch_l2", "stretch_linf", "conformal", "area", "flipped")}
        | {"seconds": round(t_part, 2), "seam_gap_mean": float(gap.mean()), "seam_gap_max": float(gap.max()),
           "seams": 1},
        "hlle_uv": {k: m_ours[k] for k in ("stretch_l2", "stretch_linf", "conformal", "area", "flipped")}
        | {"seconds": round(t_ours, 2), "seams": 0},
    }
    return v, f, corner, result, facts


def fig2(numbers):
    v, f, corner, result, facts = partition_vs_ours(FACE)
    numbers["fig2"] = facts
    numbers["fig2_more"] = [partition_vs_ours(p)[4] for p in MORE_FACES if p.exists()]
    tex = checker_texture(squares=12, size=1024)
    size = 460
    # Both previews from the same frame (the original mesh's), head-on.
    pa = preview(v, f, corner, tex, view="front", size=size)
    pb = preview(result.mesh.vertices, result.mesh.faces, result.uv, tex, view="front", size=size)
    pc = preview(v, f, corner, tex, view="three-quarter", size=size)
    pd = preview(result.mesh.vertices, result.mesh.faces, result.uv, tex, view="three-quarter", size=size)
    qa = uv_plot(v, f, corner, texture=tex, title="", size=size).crop((0, 0, size, size))
    qb = uv_plot(result.mesh.vertices, result.mesh.faces, result.uv, texture=tex, title="",
                 size=size).crop((0, 0, size, size))
    mp, mo = numbers["fig2"]["partition"], numbers["fig2"]["hlle_uv"]
    top = row([label(pa, "(c) partition + Floater, front"), label(pc, "(c) partition + Floater, 3/4"),
               label(qa, f"partition map: stretch {mp['stretch_l2']:.3f}, flipped {mp['flipped']}")])
    bottom = row([label(pb, "(d) hlle-uv, cut-free, front"), label(pd, "(d) hlle-uv, 3/4"),
                  label(qb, f"(e) hlle-uv map: stretch {mo['stretch_l2']:.3f}, flipped {mo['flipped']}")])
    img = Image.new("RGB", (top.width, top.height + bottom.height + 10), (255, 255, 255))
    img.paste(top, (0, 0))
    img.paste(bottom, (0, top.height + 10))
    return save(img, "fig2_face_partition.png")


# -------------------------------------------------------------------- Fig. 3


def picture_texture(size=1024):
    """A labelled grid texture: letters by row, digits by column, colour ramps.

    Continuity and orientation both show: any mirror, cut or fold breaks
    the letters.
    """
    u = (np.arange(size) + 0.5) / size
    rgb = np.empty((size, size, 3))
    rgb[..., 0] = 90 + 150 * u[None, :]
    rgb[..., 1] = 90 + 140 * u[::-1][:, None]
    rgb[..., 2] = 200 - 80 * u[None, :]
    img = Image.fromarray(rgb.astype(np.uint8))
    draw = ImageDraw.Draw(img)
    cells = 8
    step = size // cells
    font = _font(step // 2)
    for i in range(cells + 1):
        draw.line([(i * step, 0), (i * step, size)], fill=(30, 30, 50), width=4)
        draw.line([(0, i * step), (size, i * step)], fill=(30, 30, 50), width=4)
    for r in range(cells):
        for c in range(cells):
            draw.text(((c + 0.5) * step, (r + 0.5) * step), f"{'ABCDEFGH'[r]}{c + 1}",
                      fill=(255, 255, 255), font=font, anchor="mm")
    return img


def fig3(numbers):
    v, f, truth = synthetic.bent_strip_with_holes(n=2000, seed=3)
    t = time.perf_counter()
    result = unwrap(v, f, name="strip with 7 holes")
    seconds = time.perf_counter() - t
    m = result.metrics
    numbers["fig3"] = {
        "vertices": len(v), "faces": len(f), "holes": m["boundary_loops"] - 1,
        "seconds": round(seconds, 2),
        "shape_error_vs_truth": similarity_residual(result.uv, truth),
        **{k: m[k] for k in ("stretch_l2", "stretch_linf", "conformal", "area", "flipped",
                             "boundary_intersections", "uv_fill")},
    }
    tex = picture_texture()
    size = 460
    grey = np.full((4, 4, 3), 200, dtype=np.uint8)
    pa = preview(result.mesh.vertices, result.mesh.faces, result.uv, grey, size=size)
    pb = uv_plot(result.mesh.vertices, result.mesh.faces, result.uv, texture=tex, title="",
                 size=size).crop((0, 0, size, size))
    pc = preview(result.mesh.vertices, result.mesh.faces, result.uv, tex, size=size)
    pd = tex.resize((size, size), Image.LANCZOS)
    img = row([label(pa, f"(a) the mesh, {len(v):,} vertices, 7 holes"),
               label(pb, f"(b) hlle-uv map: stretch {m['stretch_l2']:.3f}"),
               label(pc, "(c) texture mapped to (a)"), label(pd, "(d) the texture image")])
    return save(img, "fig3_seven_holes.png", palette=False)


def main():
    numbers = {}
    paths = [fig1(numbers), fig2(numbers), fig3(numbers)]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "numbers.json").write_text(json.dumps(numbers, indent=2, default=float) + "\n")
    for p in paths:
        print(p.relative_to(REPO))
    print(json.dumps(numbers, indent=2, default=float))


if __name__ == "__main__":
    main()
