"""Regenerate the gallery of the reference scans: docs/gallery.md + docs/images/gallery/.

For every mesh in ``../shared/meshes/open`` this flattens the mesh with
hlle-uv and with libigl's LSCM and SLIM, and draws one contact sheet: a
checker-textured preview (three-quarter view) and a UV plot per method.
The metrics of every map go into the table of ``docs/gallery.md``.

Run from the repository root (takes a few minutes on two cores)::

    .venv/bin/python benchmarks/gallery.py            # every mesh
    .venv/bin/python benchmarks/gallery.py face_17k   # names containing a word

libigl is a benchmark-only dependency (``pip install -e '.[bench]'``).
SLIM starts from LSCM when LSCM is flip-free, else from Tutte's embedding
(disk-like meshes only); it is skipped above SLIM_MAX_VERTICES vertices,
where libigl's SLIM takes minutes, and capped at SLIM_ITERATIONS iterations.
The pictures are quantized to 256 colours to keep the repository small.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hlle_uv import formats as io
from hlle_uv import unwrap
from hlle_uv.formats.texture import checker_texture
from hlle_uv.geometry import (
    measures,
    topology,
)
from hlle_uv.hlle import normalize
from hlle_uv.metrics.distortion import distortion_metrics
from hlle_uv.pictures.render import preview
from hlle_uv.pictures.uvplot import _font, uv_plot

MESHES = REPO.parent / "shared" / "meshes" / "open"
OUT = REPO / "docs" / "images" / "gallery"
DOC = REPO / "docs" / "gallery.md"
PANEL = 420
SLIM_MAX_VERTICES = 50_000
SLIM_ITERATIONS = 20


def _to_unit_square(uv, faces, vertices):
    """Orientation and placement of hlle-uv's own layout, for a fair look."""
    uv = normalize.orient_counter_clockwise(uv, faces, measures.face_areas(vertices, faces))
    uv, _ = normalize.fit_unit_square(uv, margin=0.02)
    return uv


def lscm(vertices, faces):
    import igl

    loops = topology.boundary_loops(faces)
    outer = max(loops, key=len)
    # Two fixed vertices far apart on the longest loop pin LSCM's similarity.
    a = int(outer[0])
    b = int(outer[np.argmax(np.linalg.norm(vertices[outer] - vertices[a], axis=1))])
    uv, _ = igl.lscm(vertices, faces, np.array([a, b], dtype=np.int64),
                     np.array([[0.0, 0.0], [1.0, 0.0]]))
    return _to_unit_square(uv, faces, vertices)


def slim(vertices, faces, start):
    import igl

    n = len(vertices)
    if n > SLIM_MAX_VERTICES:
        return None, f"skipped: {n:,} vertices > {SLIM_MAX_VERTICES:,}"
    loops = topology.boundary_loops(faces)
    init, how = start, "LSCM start"
    if distortion_metrics(vertices, faces, start, coverage_resolution=64)["flipped"]:
        if len(loops) != 1:
            return None, "skipped: LSCM has flips and the mesh is not a disk (no flip-free start)"
        bnd = loops[0].astype(np.int32)
        circle = igl.map_vertices_to_circle(np.asfortranarray(vertices), bnd)
        init = igl.harmonic(vertices, faces, bnd.astype(np.int64), np.ascontiguousarray(circle), 1)
        how = "Tutte start"
    data = igl.slim_precompute(np.asfortranarray(vertices), np.asfortranarray(faces.astype(np.int32)),
                               np.asfortranarray(init), igl.MappingEnergyType.SYMMETRIC_DIRICHLET,
                               np.zeros(0, dtype=np.int32), np.zeros((0, 2), order="F"), 0.0)
    uv = np.asarray(igl.slim_solve(data, SLIM_ITERATIONS))[:, :2]
    if not np.all(np.isfinite(uv)):
        return None, "failed: non-finite result"
    return _to_unit_square(uv, faces, vertices), f"{how}, {SLIM_ITERATIONS} iterations"


def save_small_png(img, path):
    """PNG with a 256-colour palette in which the flip red survives.

    Median-cut merges rare colours, and the few red pixels of flipped
    triangles are exactly what must not disappear: they get their own
    palette entry back.
    """
    from hlle_uv.pictures.uvplot import FLIP_RGB

    rgb = np.asarray(img.convert("RGB"))
    red = np.all(rgb == FLIP_RGB.astype(np.uint8), axis=2)
    pal = img.convert("RGB").quantize(colors=255, method=Image.Quantize.MEDIANCUT,
                                      dither=Image.Dither.NONE)
    palette = pal.getpalette()[: 3 * 255] + [int(c) for c in FLIP_RGB]
    idx = np.asarray(pal).copy()
    idx[red] = 255
    out = Image.fromarray(idx, mode="P")
    out.putpalette(palette)
    tmp = path.with_suffix(".tmp.png")
    out.save(tmp, optimize=True)
    tmp.replace(path)


def _label(img, text):
    font = _font(15)
    out = Image.new("RGB", (img.width, img.height + 26), (255, 255, 255))
    out.paste(img, (0, 26))
    ImageDraw.Draw(out).text((6, 13), text, fill=(20, 20, 20), font=font, anchor="lm")
    return out


def _short_title(method, m):
    return (f"{method}: stretch {m['stretch_l2']:.3f}, conformal {m['conformal']:.3f}, "
            f"flipped {m['flipped']:,}")


def _sheet(panels):
    """Columns of (label, preview, plot) into one image."""
    cols = [_label(Image.fromarray(np.vstack([np.asarray(p), np.asarray(q)])), label)
            for label, p, q in panels]
    h = max(c.height for c in cols)
    out = Image.new("RGB", (sum(c.width for c in cols) + 8 * (len(cols) - 1), h), (255, 255, 255))
    x = 0
    for c in cols:
        out.paste(c, (x, 0))
        x += c.width + 8
    return out


def _pad_plot(img):
    """UV plots carry a title row; make them exactly PANEL x PANEL + title."""
    return img.resize((PANEL, PANEL * img.height // img.width)) if img.width != PANEL else img


def gallery_one(path, texture):
    mesh = io.load_mesh(path)
    v, f = mesh.vertices, mesh.faces
    rows = []
    panels = []
    t = time.perf_counter()
    result = unwrap(v, f, name=path.name, repairs=mesh.repairs)
    maps = [("hlle-uv", result.mesh.vertices, result.mesh.faces, result.uv,
             time.perf_counter() - t, "")]
    v, f = result.mesh.vertices, result.mesh.faces
    t = time.perf_counter()
    uv_lscm = lscm(v, f)
    maps.append(("LSCM (libigl)", v, f, uv_lscm, time.perf_counter() - t, ""))
    t = time.perf_counter()
    uv_slim, note = slim(v, f, uv_lscm)
    maps.append(("SLIM (libigl)", v, f, uv_slim, time.perf_counter() - t, note))
    for method, vv, ff, uv, seconds, note in maps:
        if uv is None:
            blank = Image.new("RGB", (PANEL, PANEL), (246, 246, 244))
            ImageDraw.Draw(blank).text((PANEL // 2, PANEL // 2), note, fill=(90, 90, 90),
                                       font=_font(13), anchor="mm")
            panels.append((f"{method}: {note.split(':')[0]}", blank, blank))
            rows.append({"method": method, "note": note})
            continue
        m = distortion_metrics(vv, ff, uv, boundary_loops=topology.boundary_loops(ff))
        pv = preview(vv, ff, uv, texture, size=PANEL)
        pl = uv_plot(vv, ff, uv, texture=texture, title="", size=PANEL)
        panels.append((_short_title(method, m), pv, pl.crop((0, 0, PANEL, PANEL))))
        rows.append({"method": method, "seconds": round(seconds, 2), "note": note,
                     **{k: m[k] for k in ("stretch_l2", "conformal", "area", "flipped",
                                           "boundary_intersections", "uv_fill")}})
    sheet = _sheet(panels)
    out = OUT / f"{path.stem}.png"
    save_small_png(sheet, out)
    info = {"mesh": path.name, "vertices": len(v), "faces": len(f),
            "loops": len(topology.boundary_loops(f)), "image": out.relative_to(REPO / "docs").as_posix(),
            "maps": rows}
    return info


def _fmt(x, digits=3):
    if x is None:
        return "n/a"
    if isinstance(x, float) and not np.isfinite(x):
        return "inf"
    return f"{x:.{digits}f}" if isinstance(x, float) else f"{x:,}"


def write_doc(infos):
    lines = [
        "# Gallery: the reference scans",
        "",
        "Every open mesh of `../shared/meshes/open`, flattened by hlle-uv and by",
        "libigl's LSCM and SLIM. Each sheet shows, per method, the checker-textured",
        "surface (three-quarter view, `hlle_uv.pictures.render.preview`) above its UV layout",
        "(`hlle_uv.pictures.uvplot.uv_plot`: texture faded outside the map, wireframe where edges are",
        "at least 6 px long, boundary loops thick and black, flipped triangles red, with a",
        "red dot where they are too small to see).",
        "",
        "Regenerate with `python benchmarks/gallery.py` (needs the `bench` extra). The",
        "maps of LSCM and SLIM are oriented and scaled into the unit square the same way",
        f"as hlle-uv's. SLIM: symmetric Dirichlet energy, {SLIM_ITERATIONS} iterations, started from",
        "LSCM when LSCM is flip-free, else from Tutte's embedding (disks only); skipped",
        f"above {SLIM_MAX_VERTICES:,} vertices, where libigl's SLIM takes minutes.",
        "",
        "The maps are those of the current pipeline, flip-free refinement included; where a",
        "few triangles still flip, the sheets show them in red. \"seconds\" is wall clock of",
        "one run on a shared 2-core virtual machine, so it compares methods within a row, not runs.",
        "",
        "## Making these pictures",
        "",
        "- `hlle-uv MESH --uv-plot uv.png [--uv-plot-color stretch|conformal|area] --preview p.png",
        "  [--view three-quarter|front|back|left|right|top|bottom]` draws the map just computed;",
        "  `hlle-uv plot MESH_WITH_UVS` draws any mesh that has UVs (OBJ with `vt`, seams allowed,",
        "  or GLB/glTF), e.g. another tool's output, with `--texture`, `--checker`, `--size`.",
        "- Python: `hlle_uv.pictures.uvplot.uv_plot(vertices, faces, uv, *, texture=None, color=None, title=None)`",
        "  and `hlle_uv.pictures.render.preview(vertices, faces, uv, texture, *, view='three-quarter', size=1024)`",
        "  return PIL images; `uv` is per vertex `(n, 2)` or per corner `(m, 3, 2)`.",
        "- Views are taken in a frame that follows the surface: \"front\" looks at the side its",
        "  area-weighted mean normal points to, with the model's +y up (`frame='model'`: +z front).",
        "- Rendering is a vectorized numpy rasterizer (z-buffer, two-sided Lambert, bilinear",
        "  perspective-correct texturing), no GL: see [paper.md](paper.md#how-the-pictures-are-made).",
        "",
        "",
        "| mesh | vertices | loops | method | stretch L2 | conformal | area | flipped | boundary crossings | seconds |",
        "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for info in infos:
        for k, r in enumerate(info["maps"]):
            head = (f"{info['mesh']} | {info['vertices']:,} | {info['loops']}" if k == 0 else " | | ")
            if "stretch_l2" not in r:
                lines.append(f"| {head} | {r['method']} | {r['note']} | | | | | |")
                continue
            lines.append(
                f"| {head} | {r['method']} | {_fmt(r['stretch_l2'])} | {_fmt(r['conformal'])} | "
                f"{_fmt(r['area'])} | {_fmt(r['flipped'])} | {_fmt(r['boundary_intersections'])} | "
                f"{r['seconds']:.1f} |")
    lines.append("")
    for info in infos:
        lines += [f"## {info['mesh']}", "",
                  (f"{info['vertices']:,} vertices, {info['faces']:,} triangles, "
                  f"{info['loops']} boundary loop{'s' if info['loops'] != 1 else ''}."), ""]
        notes = [f"{r['method']}: {r['note']}" for r in info["maps"] if r.get("note")]
        if notes:
            lines += ["; ".join(notes) + ".", ""]
        lines += [f"![{info['mesh']}]({info['image']})", ""]
    tmp = DOC.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(DOC)


def main(argv):
    OUT.mkdir(parents=True, exist_ok=True)
    texture = checker_texture(squares=8, size=1024)
    paths = sorted(p for p in MESHES.iterdir() if p.suffix.lower() in (".obj", ".off", ".ply"))
    if argv:
        paths = [p for p in paths if any(a in p.name for a in argv)]
    cache = OUT / "gallery.json"
    infos = json.loads(cache.read_text()) if cache.exists() else []
    done = {i["mesh"]: i for i in infos}
    for path in paths:
        t = time.perf_counter()
        done[path.name] = gallery_one(path, texture)
        print(f"{path.name}: {time.perf_counter() - t:.1f} s", flush=True)
        # After every mesh, so that an interrupted run leaves pictures and
        # table in agreement.
        infos = [done[k] for k in sorted(done)]
        cache.write_text(json.dumps(infos, indent=1, default=float) + "\n")
        write_doc(infos)


if __name__ == "__main__":
    main(sys.argv[1:])
