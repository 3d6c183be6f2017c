"""Refusal and repair of meshes before unwrapping (hlle_uv.geometry.checks)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_mesh_files

from hlle_uv.errors import InputError
from hlle_uv.geometry import measures, topology
from hlle_uv.geometry.checks import check_open_surface, clean, validate_arrays
from hlle_uv.surface import Mesh


def grid(n=6):
    """Open (n x n)-vertex unit-square grid, consistently oriented (+z)."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    vertices = np.column_stack([x.ravel(), y.ravel(), 0.1 * x.ravel() * y.ravel()])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    faces = np.concatenate(
        [np.column_stack([a, a + 1, a + n + 1]), np.column_stack([a, a + n + 1, a + n])]
    )
    return vertices, faces


def moebius(n=24):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    centre = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    # The width direction turns by half a revolution along the loop.
    w = 0.3 * np.column_stack(
        [np.cos(t / 2) * np.cos(t), np.cos(t / 2) * np.sin(t), np.sin(t / 2)]
    )
    vertices = np.concatenate([centre + w, centre - w])  # top 0..n-1, bottom n..2n-1
    top, bottom = np.arange(n), np.arange(n) + n
    nxt_top = np.append(top[1:], bottom[0])  # the twist glues top to bottom
    nxt_bottom = np.append(bottom[1:], top[0])
    faces = np.concatenate([
        np.column_stack([top, bottom, nxt_bottom]),
        np.column_stack([top, nxt_bottom, nxt_top]),
    ])
    return vertices, faces


def tetrahedron():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    return vertices, faces


def refuse(vertices, faces, pattern):
    with pytest.raises(InputError, match=pattern) as info:
        check_open_surface(Mesh(np.asarray(vertices), np.asarray(faces)))
    message = str(info.value)
    assert "\n" not in message and message
    return message


def test_valid_grid_passes_unchanged():
    v, f = grid()
    out = check_open_surface(Mesh(v, f, name="grid"))
    assert out.repairs == ()
    assert out.vertices.dtype == np.float64 and out.faces.dtype == np.int64
    np.testing.assert_array_equal(out.faces, f)
    assert out.name == "grid"


def test_raw_lists_are_accepted():
    v, f = grid(3)
    out = check_open_surface(Mesh(v.tolist(), f.tolist()))
    assert out.faces.shape == (8, 3)


def test_no_faces():
    v, _ = grid()
    refuse(v, np.zeros((0, 3), int), "no faces")


def test_bad_shapes():
    v, f = grid()
    refuse(v[:, :2], f, r"shape \(n, 3\)")
    refuse(v, f[:, :2], r"shape \(m, 3\)")


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates(value):
    v, f = grid()
    v[3, 1] = value
    refuse(v, f, "1 vertex with NaN or infinite coordinates")


@pytest.mark.parametrize("index", [-1, 36, 10**12])
def test_out_of_range_index(index):
    v, f = grid()
    f = f.copy()
    f[2, 1] = index
    refuse(v, f, r"1 face with vertex indices outside 0\.\.35")


def test_float_indices():
    v, f = grid()
    out = check_open_surface(Mesh(v, f.astype(float)))
    assert out.faces.dtype == np.int64
    refuse(v, f + 0.5, "integers")


def test_fewer_than_three_distinct_vertices():
    v = np.array([[0, 0, 0], [1, 1, 1], [0, 0, 0], [1, 1, 1.0]])
    refuse(v, [[0, 1, 2], [1, 2, 3]], "fewer than 3 distinct vertices")


def test_non_manifold_edge():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]])
    f = [[0, 1, 2], [1, 0, 3], [0, 1, 4]]
    refuse(v, f, r"^1 non-manifold edge \(shared by more than two faces\)$")


def test_bowtie_vertex():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0.0]])
    refuse(v, [[0, 1, 2], [0, 3, 4]], "^1 non-manifold vertex")


def test_two_boundary_fans_on_a_vertex():
    # Two grid patches glued at one corner vertex (a boundary vertex with
    # two boundary fans).
    v, f = grid(3)
    v2 = v.copy()
    v2[:, :2] = -v2[:, :2]
    vertices = np.concatenate([v, v2[1:]])
    remap = np.concatenate([[0], np.arange(1, 9) + 9 - 1])
    faces = np.concatenate([f, remap[f]])
    refuse(vertices, faces, "^1 non-manifold vertex")


def test_several_components():
    v, f = grid(3)
    vertices = np.concatenate([v, v + [5, 0, 0], v + [10, 0, 0]])
    faces = np.concatenate([f, f + 9, f + 18])
    refuse(
        vertices, faces,
        "^the mesh has 3 connected components; hlle-uv needs one connected surface$",
    )


def test_closed_surface():
    refuse(*tetrahedron(), "^no boundary: hlle-uv flattens open surfaces$")


def test_moebius_strip():
    v, f = moebius()
    # Sanity: a manifold strip with a boundary (whose half-edges cannot be
    # consistently directed, hence no boundary_loops here).
    _, counts, _ = topology.edge_counts(f)
    assert counts.max() == 2 and (counts == 1).sum() == 2 * 24
    assert len(topology.nonmanifold_vertices(f, len(v))) == 0
    refuse(v, f, "not orientable")


def test_checks_run_in_pairs_but_refuse_in_order(monkeypatch):
    """Bowties and orientation are checked on two cores; bowties still come first."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0.0]])

    def broken(*args, **kwargs):
        raise RuntimeError("orientation pass failed")

    monkeypatch.setattr(topology, "orientation_flips", broken)
    refuse(v, [[0, 1, 2], [0, 3, 4]], "^1 non-manifold vertex")
    refuse(*tetrahedron(), "^no boundary: hlle-uv flattens open surfaces$")
    # With nothing else wrong, the failure itself is not swallowed.
    with pytest.raises(RuntimeError, match="orientation pass failed"):
        check_open_surface(Mesh(*grid(3)))


def test_inconsistent_orientation_is_repaired():
    v, f = grid(8)
    rng = np.random.default_rng(0)
    flipped = rng.random(len(f)) < 0.3
    bad = f.copy()
    bad[flipped] = bad[flipped][:, ::-1]
    assert not topology.orientation_consistent(bad)
    out = check_open_surface(Mesh(v, bad))
    assert topology.orientation_consistent(out.faces)
    assert out.repairs == (
        f"re-oriented {int(flipped.sum())} faces for consistent orientation",
    )
    # The majority orientation (the original one) is kept.
    normals = measures.face_normals(out.vertices, out.faces)
    assert np.all(normals[:, 2] > 0)
    np.testing.assert_array_equal(np.sort(out.faces, 1), np.sort(f, 1))


def test_orientation_majority_is_area_weighted():
    _v, f = grid(3)
    assert not topology.orientation_flips(f).any()
    # Reverse 5 of 8 faces, but give the 3 untouched faces most of the area.
    bad = f.copy()
    bad[:5] = bad[:5, ::-1]
    weights = np.array([1, 1, 1, 1, 1, 10, 10, 10.0])
    flips = topology.orientation_flips(bad, weights=weights)
    np.testing.assert_array_equal(flips, np.arange(8) < 5)
    by_count = topology.orientation_flips(bad)
    np.testing.assert_array_equal(by_count, np.arange(8) >= 5)


def test_clean_removes_and_reports():
    v, f = grid(3)
    extra = np.array([[0, 0, 9.0]])
    vertices = np.concatenate([v[:4], extra, v[4:]])  # unreferenced vertex 4
    remap = np.where(np.arange(9) >= 4, np.arange(9) + 1, np.arange(9))
    faces = remap[f]
    faces = np.concatenate([faces, faces[[0]][:, ::-1], [[0, 1, 1]]])
    out = clean(Mesh(vertices, faces))
    assert out.repairs == (
        "removed 1 zero-area face",
        "removed 1 duplicate face",
        "removed 1 unreferenced vertex",
    )
    np.testing.assert_array_equal(out.vertices, v)
    np.testing.assert_array_equal(out.faces, f)


def test_clean_is_identity_on_clean_mesh():
    v, f = grid(3)
    mesh = Mesh(v, f)
    assert clean(mesh) is mesh


def test_check_open_surface_cleans_api_arrays():
    v, f = grid(4)
    faces = np.concatenate([f, f[:2]])
    vertices = np.concatenate([v, [[7, 7, 7.0]]])
    out = check_open_surface(Mesh(vertices, faces))
    assert out.repairs == ("removed 2 duplicate faces", "removed 1 unreferenced vertex")
    assert out.n_vertices == 16


def test_validate_arrays_huge_unsigned_indices():
    v, f = grid(3)
    f = f.astype(np.uint64)
    f[0, 0] = np.iinfo(np.uint64).max
    with pytest.raises(InputError, match="outside"):
        validate_arrays(v, f)


# ------------------------------------------------------- shared meshes


def _load(path):
    from hlle_uv.formats import load_mesh

    return load_mesh(path)


@pytest.mark.parametrize(
    "path", shared_mesh_files("closed"), ids=lambda p: p.name
)
def test_shared_closed_meshes_are_refused(path):
    with pytest.raises(InputError, match="^no boundary: hlle-uv flattens open surfaces$"):
        check_open_surface(_load(path))


MESSY = {
    "bunny_nonmanifold.ply": r"^\d[\d,]* non-manifold edges \(shared by more than two faces\)$",
    "truck_50_components.obj": "^the mesh has 50 connected components; hlle-uv needs one connected surface$",
}


@pytest.mark.parametrize("path", shared_mesh_files("messy"), ids=lambda p: p.name)
def test_shared_messy_meshes(path):
    mesh = _load(path)
    if path.name == "inconsistent_orientation.obj":
        assert not topology.orientation_consistent(mesh.faces)
        out = check_open_surface(mesh)
        assert topology.orientation_consistent(out.faces)
        assert any(r.startswith("re-oriented ") for r in out.repairs)
        # Every face is either kept or reversed, nothing else.
        np.testing.assert_array_equal(np.sort(out.faces, 1), np.sort(mesh.faces, 1))
    else:
        assert path.name in MESSY, f"no expectation for {path.name}"
        with pytest.raises(InputError, match=MESSY[path.name]):
            check_open_surface(mesh)


def test_no_shared_meshes_means_empty_lists(shared_meshes):
    # With the folder present, both kinds must be populated.
    assert shared_mesh_files("closed") and shared_mesh_files("messy")


# ------------------------------------------- fast paths against references


def _messy_faces(n=9, seed=0):
    """Grid faces, shuffled, with reversed duplicates, degenerate faces
    (also pairs sharing an edge (a, a)) and two vertices glued into bowties."""
    v, f = grid(n)
    rng = np.random.default_rng(seed)
    f = f.copy()
    f[f == len(v) - 1] = 0  # a corner glued onto the opposite corner
    f[f == n * (n // 2) + n // 2] = 1  # an interior vertex onto a boundary one
    extra = [f[::5][:, ::-1], f[:4][:, [0, 0, 1]], f[:4][:, [0, 0, 2]], f[5:7][:, [1, 2, 1]]]
    faces = np.concatenate([f] + extra)
    return v, faces[rng.permutation(len(faces))]


def test_edge_counts_matches_unique():
    _, f = _messy_faces()
    edges, counts, inverse = topology.edge_counts(f)
    key = np.sort(topology.directed_edges(f), axis=1)
    ref, ref_inverse, ref_counts = np.unique(
        key, axis=0, return_inverse=True, return_counts=True
    )
    np.testing.assert_array_equal(edges, ref)
    np.testing.assert_array_equal(counts, ref_counts)
    np.testing.assert_array_equal(inverse, ref_inverse.reshape(-1))
    assert edges.dtype == counts.dtype == inverse.dtype == np.int64


def test_connected_components_labels_match_full_adjacency():
    from scipy.sparse import csgraph

    _v, f = grid(4)
    faces = np.concatenate([f + 16, f])  # component of vertex 0 found second
    n = 40  # 8 unreferenced vertices, one component each
    ref = csgraph.connected_components(topology.vertex_adjacency(faces, n), directed=False)
    got = topology.connected_components(faces, n)
    assert got[0] == ref[0] == 10
    np.testing.assert_array_equal(got[1], ref[1])
    assert got[1].dtype == np.int64


@pytest.mark.parametrize("seed", range(5))
def test_graph_components_number_them_as_scipy_does(seed):
    """Union-find labels every component by its lowest node, as scipy's
    connected_components does, on random sparse graphs with isolated nodes,
    self-loops and repeated edges."""
    from scipy import sparse
    from scipy.sparse import csgraph

    rng = np.random.default_rng(seed)
    n, k = 500, int(rng.integers(0, 600))
    a, b = rng.integers(0, n, k), rng.integers(0, n, k)
    ref = csgraph.connected_components(
        sparse.coo_matrix((np.ones(k), (a, b)), shape=(n, n)), directed=False)
    got = topology.graph_components(n, a, b)
    assert got[0] == ref[0]
    np.testing.assert_array_equal(got[1], ref[1])


def test_graph_components_refuse_out_of_range_ends():
    with pytest.raises(IndexError):
        topology.graph_components(3, [0, 1], [1, 3])
    with pytest.raises(IndexError):
        topology.graph_components(3, [-1], [1])
    assert topology.graph_components(0, [], [])[0] == 0


def _nonmanifold_reference(faces, n_vertices):
    """Components of the corner graph, every pair of half-edge ends tested."""
    import scipy.sparse as sp
    from scipy.sparse import csgraph

    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    _, counts, inverse = topology.edge_counts(faces)
    h = np.arange(3 * m)
    f_of, j_of = h % m, h // m
    start, end = f_of * 3 + j_of, f_of * 3 + (j_of + 1) % 3
    interior = np.flatnonzero(counts[inverse] == 2)
    order = interior[np.argsort(inverse[interior], kind="stable")]
    h1, h2 = order[0::2], order[1::2]
    cv = faces.reshape(-1)
    a = np.concatenate([start[h1], start[h1], end[h1], end[h1]])
    b = np.concatenate([start[h2], end[h2], start[h2], end[h2]])
    keep = cv[a] == cv[b]
    graph = sp.coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])), shape=(3 * m, 3 * m))
    _, labels = csgraph.connected_components(graph, directed=False)
    fans = np.unique(cv * np.int64(3 * m) + labels)
    return np.flatnonzero(np.bincount(fans // (3 * m), minlength=n_vertices) > 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_nonmanifold_vertices_matches_reference(seed):
    v, f = _messy_faces(seed=seed)
    got = topology.nonmanifold_vertices(f, len(v))
    ref = _nonmanifold_reference(f, len(v))
    assert len(ref) >= 2
    np.testing.assert_array_equal(got, ref)
    assert got.dtype == np.int64


def test_duplicate_faces_fast_and_lexsort_paths_agree():
    from hlle_uv.geometry.checks import _duplicate_faces

    _, f = _messy_faces()
    fast = _duplicate_faces(f, 81)
    # An index bound of 2**21 or more takes the lexsort path.
    np.testing.assert_array_equal(fast, _duplicate_faces(f, 2**21))
    key = np.sort(f, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    np.testing.assert_array_equal(~fast, np.isin(np.arange(len(f)), first))


def test_fewer_than_three_distinct_vertices_beyond_the_first_faces():
    # Thousands of faces on two positions, then one face that adds a third.
    v = np.array([[0, 0, 0], [1, 1, 1], [0, 0, 0], [2, 0, 0.0]])
    f = np.tile([[0, 1, 2]], (5000, 1))
    refuse(v, f, "fewer than 3 distinct vertices")
    out = check_open_surface(Mesh(v, np.concatenate([f, [[0, 1, 3]]])))
    assert out.n_faces == 1  # the rest had zero area


@pytest.mark.parametrize("case", ["random", "fan", "empty"])
def test_unique_pairs_are_np_unique_of_the_combined_keys(case):
    """Same pairs in the same order, inverse and counts, also with a bucket
    too big for the insertion sort (a fan of 100 triangles at vertex 0)."""
    rng = np.random.default_rng(2)
    if case == "random":
        major, minor = rng.integers(0, 300, 5000), rng.integers(0, 40, 5000)
    elif case == "fan":
        major = np.r_[np.zeros(200, dtype=int), rng.integers(0, 5, 50)]
        minor = np.r_[rng.integers(0, 120, 200), rng.integers(0, 5, 50)]
    else:
        major = minor = np.zeros(0, dtype=int)
    n_major = 300 if case == "random" else 5
    pairs, inverse, counts = topology.unique_pairs(major, minor, n_major)
    keys, expected_inverse, expected_counts = np.unique(
        major.astype(np.int64) * 1000 + minor, return_inverse=True, return_counts=True)
    assert np.array_equal(pairs[:, 0] * 1000 + pairs[:, 1], keys)
    assert np.array_equal(inverse, expected_inverse)
    assert np.array_equal(counts, expected_counts)
