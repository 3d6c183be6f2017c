"""Write sample_meshes/closed/triple_torus.obj: a closed surface of genus 3.

Three tori side by side, overlapping, united by a mesh boolean (needs
``pip install manifold3d trimesh``; neither is a dependency of hlle-uv).
A test input for cutting handles: hlle-uv maps it as an atlas.
"""

from pathlib import Path

import numpy as np
import trimesh


def main():
    parts = []
    for k in range(3):
        torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35, major_sections=64,
                                       minor_sections=24)
        torus.apply_translation([1.7 * k, 0.0, 0.0])
        parts.append(torus)
    united = trimesh.boolean.union(parts, engine="manifold")
    assert united.is_watertight and united.euler_number == -4  # genus 3
    out = Path(__file__).with_name("closed") / "triple_torus.obj"
    lines = ["# triple_torus.obj: closed, genus 3 (sample_meshes/make_triple_torus.py)"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(united.vertices)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(united.faces)]
    out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
