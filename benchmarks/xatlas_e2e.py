"""xatlas end to end, as one process: the peer of a whole ``hlle-uv MESH -o OUT.glb`` run.

Usage::

    python benchmarks/xatlas_e2e.py MESH OUT.glb

Loads ``MESH`` with trimesh (as one mesh, not processed), charts and packs it
with ``xatlas.parametrize`` (its defaults, as ``benchmarks/atlas.py`` calls it
in process), and writes ``OUT.glb`` with those UVs and a 1024 px checker
texture, as hlle-uv's output holds one.  ``benchmarks/atlas.py`` times this
script as a whole process (Python's start, imports, load, solve, write),
alternating with the hlle-uv command.
"""

from __future__ import annotations

import sys


def main(source, target):
    import numpy as np
    import trimesh
    import xatlas
    from PIL import Image

    mesh = trimesh.load(source, force="mesh", process=False)
    vertices = np.asarray(mesh.vertices, dtype=np.float32)
    faces = np.asarray(mesh.faces, dtype=np.uint32)
    vmapping, indices, uvs = xatlas.parametrize(vertices, faces)
    # An 8 x 8 checker of 1024 px, hlle-uv's default texture.
    squares = (np.arange(1024) // 128)
    checker = np.where((squares[:, None] + squares[None, :]) % 2 == 0, 230, 40).astype(np.uint8)
    image = Image.fromarray(np.repeat(checker[:, :, None], 3, axis=2))
    material = trimesh.visual.material.PBRMaterial(baseColorTexture=image)
    out = trimesh.Trimesh(vertices[vmapping], indices, process=False,
                          visual=trimesh.visual.TextureVisuals(uv=uvs, material=material))
    out.export(target)


if __name__ == "__main__":
    main(*sys.argv[1:3])
