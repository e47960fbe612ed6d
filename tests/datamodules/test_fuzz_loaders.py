"""Property-based fuzzing of loading, normalisation and sampling with generated broken meshes.

Every stage either returns valid output or raises ValueError/FileNotFoundError (the clean errors
prepare reports per shape); anything else, or a native crash, fails the test.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from datamodules.mesh_folder import MESH_EXTENSIONS, load_normalized_mesh
from datamodules.sources import GeometrySettings, SourceItem, compute_samples, load_geometry
from geometry.mesh_sdf import MeshSignedDistance, validate_mesh_arrays
from geometry.normalize import normalize_vertices
from geometry.sampling import near_surface_positions, sample_mesh_surface

CLEAN_ERRORS = (ValueError, FileNotFoundError)
# Each property runs twice: 150 examples in the default suite (a second or so), and a deep run of 5000 examples
# in the slow set (`make test-slow`).
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
DEEP_FUZZ = settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
GROUND_Z = -1.0
QUERY = np.random.default_rng(0).uniform(-1.1, 1.1, (64, 3)).astype(np.float32)

coordinate = st.one_of(
    st.floats(-2.0, 2.0, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e-300, 1e30, -1e30, 1e300, -1e300, float("nan"), float("inf"), float("-inf")]),
)


@st.composite
def broken_meshes(draw) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) with NaN/inf/huge values, faces (F, 3) with out-of-range and repeated indices.

    Often starts from a real tetrahedron or box so that valid meshes are generated too.
    """
    base = draw(st.sampled_from(["random", "tetra", "box"]))
    if base == "random":
        n = draw(st.integers(0, 8))
        vertices = np.array(draw(st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=n, max_size=n)),
                            dtype=np.float64).reshape(-1, 3)  # fmt: skip
        faces = np.zeros((0, 3), dtype=np.int64)
    else:
        mesh = (
            trimesh.creation.box()
            if base == "box"
            else trimesh.Trimesh(
                [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
                process=False,
            )
        )
        vertices = np.asarray(mesh.vertices, dtype=np.float64) * draw(st.sampled_from([1.0, 1e-30, 1e30, 1e300]))
        faces = np.asarray(mesh.faces, dtype=np.int64)
        for _ in range(draw(st.integers(0, 3))):  # poison some coordinates
            vertices[draw(st.integers(0, len(vertices) - 1)), draw(st.integers(0, 2))] = draw(coordinate)
    n_v = max(len(vertices), 1)
    extra = draw(st.lists(st.tuples(*[st.integers(-2, n_v + 2)] * 3), max_size=5))
    if extra:
        faces = np.vstack([faces, np.array(extra, dtype=np.int64)])
    if len(faces) and draw(st.booleans()):  # degenerate: collapse some faces
        faces[draw(st.integers(0, len(faces) - 1))] = draw(st.integers(0, n_v - 1))
    return vertices, faces


def _check_normalised(vertices: np.ndarray) -> None:
    assert np.all(np.isfinite(vertices))
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    assert float(np.max(hi - lo)) == pytest.approx(2.0, rel=1e-6)
    np.testing.assert_allclose((lo + hi)[:2] / 2, 0.0, atol=1e-6)
    assert lo[2] == pytest.approx(GROUND_Z, abs=1e-6)


ARRAYS = {"mesh": broken_meshes(), "dtype": st.sampled_from([np.int64, np.int32, np.uint32, np.float64])}


@FUZZ
@given(**ARRAYS)
def test_arrays_validate_normalise_distance_and_sample_cleanly(mesh, dtype):
    _arrays_validate_normalise_distance_and_sample_cleanly(mesh, dtype)


@pytest.mark.slow
@DEEP_FUZZ
@given(**ARRAYS)
def test_arrays_validate_normalise_distance_and_sample_cleanly_deep(mesh, dtype):
    _arrays_validate_normalise_distance_and_sample_cleanly(mesh, dtype)


def _arrays_validate_normalise_distance_and_sample_cleanly(mesh, dtype):
    vertices, faces = mesh
    try:
        faces = faces.astype(dtype)
    except (OverflowError, ValueError):
        return
    try:
        v, f = validate_mesh_arrays(vertices, faces)
    except CLEAN_ERRORS:
        event("arrays: rejected by validation")
        return
    assert np.all(np.isfinite(v[np.unique(f)])) and f.min() >= 0 and f.max() < len(v)
    used = v[np.unique(f)]
    try:
        normalised, norm = normalize_vertices(used, ground_z=GROUND_Z)
    except CLEAN_ERRORS:
        event("arrays: rejected by normalisation")
        return
    _check_normalised(normalised)
    np.testing.assert_allclose(norm.invert(normalised), used, rtol=1e-6, atol=1e-9 * float(np.abs(used).max()))
    sdf = MeshSignedDistance(v, f)  # raw, unnormalised input: libigl must survive it
    values = sdf(used[:4] + 0.01 * np.ptp(used, axis=0))
    assert values.dtype == np.float32 and values.shape == (min(4, len(used)),)
    assert np.all(np.abs(sdf.winding_number(used[:4])) < 1e6)
    remap = {int(old): new for new, old in enumerate(np.unique(f))}
    local = trimesh.Trimesh(normalised, np.vectorize(remap.get)(f).reshape(-1, 3), process=False)
    try:
        points, normals, index = sample_mesh_surface(local, 32, seed=0)
    except CLEAN_ERRORS:
        event("arrays: rejected by sampling")
        return
    event("arrays: sampled")
    assert points.shape == (32, 3) and np.all(np.isfinite(points)) and np.all(np.isfinite(normals))
    assert np.all(np.abs(points) <= 1.0 + 1e-5) and index.min() >= 0
    near = near_surface_positions(points, 16, seed=0)
    assert near.shape == (16, 3) and np.all(np.isfinite(near))


def _load_and_sample(path: Path) -> None:
    try:
        mesh, _ = load_normalized_mesh(path, up_axis="z", ground_z=GROUND_Z)
    except CLEAN_ERRORS as exc:
        assert str(path) in str(exc) and "\n" not in str(exc).strip()
        event(f"file: rejected when loading ({str(exc).split(': ', 1)[1][:30]})")
        return
    assert len(mesh.faces) > 0
    _check_normalised(np.asarray(mesh.vertices))
    item = SourceItem(shape_id="fuzz", kind="mesh", path=str(path))
    try:
        geometry = load_geometry(item, GeometrySettings(seed=0, up_axis="z", ground_z=GROUND_Z))
        out = compute_samples(geometry, QUERY, n_near=32, n_surface=16, seed=0)
    except CLEAN_ERRORS:
        event("file: rejected when sampling")
        return
    event("file: prepared")
    assert out["uniform_sdf"].shape == (len(QUERY),) and out["near_points"].shape == (32, 3)
    assert all(np.all(np.isfinite(a)) for a in out.values())


RANDOM_BYTES = {
    "data": st.binary(min_size=0, max_size=400), "suffix": st.sampled_from(MESH_EXTENSIONS),
    "magic": st.sampled_from([b"", b"ply\nformat binary_little_endian 1.0\n", b"OFF\n", b"glTF", b"solid x\n",
                              b"v 0 0 0\n", b"\xff\xfe", b"\xef\xbb\xbf"]),
}  # fmt: skip


@FUZZ
@given(**RANDOM_BYTES)
def test_random_bytes_with_mesh_extensions(data, suffix, magic):
    _random_bytes_with_mesh_extensions(data, suffix, magic)


@pytest.mark.slow
@DEEP_FUZZ
@given(**RANDOM_BYTES)
def test_random_bytes_with_mesh_extensions_deep(data, suffix, magic):
    _random_bytes_with_mesh_extensions(data, suffix, magic)


def _random_bytes_with_mesh_extensions(data, suffix, magic):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"random{suffix}"
        path.write_bytes(magic + data)
        _load_and_sample(path)


def _write_text(vertices: np.ndarray, faces: np.ndarray, fmt: str) -> str:
    def num(x: float) -> str:
        return repr(float(x))

    if fmt == "obj":
        return "".join(f"v {num(a)} {num(b)} {num(c)}\n" for a, b, c in vertices) + "".join(
            f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces
        )
    if fmt == "off":
        return (
            f"OFF\n{len(vertices)} {len(faces)} 0\n"
            + "".join(f"{num(a)} {num(b)} {num(c)}\n" for a, b, c in vertices)
            + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
        )
    if fmt == "ply":
        header = (
            f"ply\nformat ascii 1.0\nelement vertex {len(vertices)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
        )
        return (
            header
            + "".join(f"{num(a)} {num(b)} {num(c)}\n" for a, b, c in vertices)
            + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
        )
    lines = ["solid fuzz"]  # ASCII STL: one facet per face, vertices inline (out-of-range -> skipped)
    for face in faces:
        if all(0 <= i < len(vertices) for i in face):
            lines += ["facet normal 0 0 0", "outer loop", *(f"vertex {' '.join(num(x) for x in vertices[i])}"
                                                            for i in face), "endloop", "endfacet"]  # fmt: skip
    return "\n".join([*lines, "endsolid fuzz"]) + "\n"


GENERATED_FILES = {
    "mesh": broken_meshes(),
    "fmt": st.sampled_from(["obj", "off", "ply", "stl"]),
    "damage": st.sampled_from(["none", "truncate", "utf16", "garble"]),
    "cut": st.floats(0.0, 1.0),
}


@FUZZ
@given(**GENERATED_FILES)
def test_generated_mesh_files_load_or_fail_cleanly(mesh, fmt, damage, cut):
    _generated_mesh_files_load_or_fail_cleanly(mesh, fmt, damage, cut)


@pytest.mark.slow
@DEEP_FUZZ
@given(**GENERATED_FILES)
def test_generated_mesh_files_load_or_fail_cleanly_deep(mesh, fmt, damage, cut):
    _generated_mesh_files_load_or_fail_cleanly(mesh, fmt, damage, cut)


def _generated_mesh_files_load_or_fail_cleanly(mesh, fmt, damage, cut):
    vertices, faces = mesh
    text = _write_text(vertices.tolist(), faces.tolist(), fmt)
    data = text.encode()
    if damage == "truncate":
        data = data[: int(cut * len(data))]
    elif damage == "utf16":
        data = text.encode("utf-16")
    elif damage == "garble" and data:
        position = int(cut * (len(data) - 1))
        data = data[:position] + b"\x00\xff#" + data[position + 1 :]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"generated.{fmt}"
        path.write_bytes(data)
        _load_and_sample(path)
