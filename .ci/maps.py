"""The maps of one install of hlle-uv, to compare two installs' maps.

    python .ci/maps.py write OUT.npz [MESH ...]    # the bundled samples by default
    python .ci/maps.py compare A.npz B.npz [--tolerance 1e-12]

``write`` flattens each mesh with the command line's defaults (one BLAS
thread) using whatever ``hlle_uv`` the interpreter imports, and stores the
UVs by file name.  By default the meshes are the bundled samples and, where
``../shared/meshes`` is there, two curved scans whose refinement runs long
enough that a changed last bit in any loop would show; ``compare`` exits 1 when a mesh is missing from either
file or any UV differs by more than the tolerance.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = [REPO.parent / "shared" / "meshes" / "open" / name
          for name in ("bunny_5holes.obj", "face_17k.obj")]


def write(out, meshes):
    import hlle_uv
    from hlle_uv.formats import load_mesh

    maps = {}
    default = (sorted((REPO / "sample_meshes").glob("*.obj"))
               + sorted((REPO / "sample_meshes" / "closed").glob("*.obj"))
               + [p for p in SHARED if p.is_file()])
    for path in meshes or default:
        mesh = load_mesh(path)
        try:
            maps[Path(path).name] = hlle_uv.unwrap(mesh.vertices, mesh.faces).uv
        except hlle_uv.TopologyError:  # the closed genus-3 sample: an atlas
            maps[Path(path).name] = hlle_uv.unwrap_atlas(mesh.vertices, mesh.faces,
                                                         margin=0.02).uv
    np.savez(out, **maps)
    print(f"{out}: {len(maps)} maps from hlle_uv {hlle_uv.__version__} at {hlle_uv.__file__}")


def compare(a, b, tolerance):
    with np.load(a) as first, np.load(b) as second:
        if sorted(first.files) != sorted(second.files):
            print(f"different meshes: {sorted(first.files)} vs {sorted(second.files)}")
            return 1
        worst = 0.0
        for name in sorted(first.files):
            x, y = first[name], second[name]
            if x.shape != y.shape:
                print(f"{name}: shapes {x.shape} vs {y.shape}")
                return 1
            difference = float(np.max(np.abs(x - y))) if x.size else 0.0
            print(f"{name}: {len(x)} vertices, largest UV difference {difference:.3g}")
            worst = max(worst, difference)
    print(f"largest difference {worst:.3g} (tolerance {tolerance:g})")
    return 0 if worst <= tolerance else 1


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("write")
    w.add_argument("out")
    w.add_argument("meshes", nargs="*")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--tolerance", type=float, default=1e-12)
    args = parser.parse_args(argv)
    if args.command == "write":
        write(args.out, args.meshes)
        return 0
    return compare(args.a, args.b, args.tolerance)


if __name__ == "__main__":
    sys.exit(main())
