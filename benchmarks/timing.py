"""What the benchmarks share: /usr/bin/time -v's report, binary PLY files.

Benchmark-only; never imported by the package.
"""

from __future__ import annotations

import re

import numpy as np


def time_v(stderr):
    """Split ``/usr/bin/time -v``'s report off a command's stderr.

    Returns
    -------
    own : str
        The command's own stderr (time's "Command exited ..." line removed).
    seconds : float or None
        Wall clock.
    peak_mib : float or None
        Maximum resident set size.
    """
    at = stderr.rfind("\tCommand being timed:")
    own, report = (stderr[:at], stderr[at:]) if at >= 0 else (stderr, "")
    own = re.sub(r"Command (exited with non-zero status|terminated by signal) \d+\n?$", "", own)
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (?:(\d+):)?(\d+):([\d.]+)",
                     report)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", report)
    seconds = None
    if wall:
        hours, minutes, secs = wall.groups()
        seconds = int(hours or 0) * 3600 + int(minutes) * 60 + float(secs)
    return own, seconds, (int(rss.group(1)) / 1024.0 if rss else None)


def write_ply(path, vertices, faces, *, dtype="<f4"):
    """Binary little-endian PLY: x, y, z as ``dtype`` (``"<f4"`` float,
    ``"<f8"`` double); faces as uchar-counted int lists."""
    vertices = np.ascontiguousarray(vertices, dtype=dtype)
    kind = {"<f4": "float", "<f8": "double"}[np.dtype(dtype).str]
    face_rows = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face_rows["n"] = 3
    face_rows["i"] = faces
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertices)}\n"
              f"property {kind} x\nproperty {kind} y\nproperty {kind} z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as out:
        out.write(header.encode("ascii"))
        out.write(vertices.tobytes())
        out.write(face_rows.tobytes())
