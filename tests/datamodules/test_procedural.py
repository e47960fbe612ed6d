"""Procedural families: determinism, normalisation, exact surface samples, labels, symmetry, connectivity."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from datamodules.procedural import FAMILIES, ProceduralShape, family_ground_z, family_label_names, make_shape
from datamodules.procedural.airplanes import _COMMON_RANGES, _EXTREME_RANGES, _one_off_fits

FAMILY_NAMES = ["airplanes", "chairs", "tables", "cars"]
RARE = "airplanes:rare"  # the airplanes' rare designs (`rare_share`), checked like a family of their own
SEED = 7


def _family(case: str) -> str:
    return case.split(":")[0]


@pytest.fixture(scope="module")
def shapes() -> dict[str, list[ProceduralShape]]:
    out = {f: [make_shape(f, i, SEED) for i in range(40)] for f in FAMILY_NAMES}
    out[RARE] = [make_shape("airplanes", i, SEED, rare_share=1.0) for i in range(12)]
    return out


def test_family_api():
    assert sorted(FAMILIES) == sorted(FAMILY_NAMES)
    assert family_label_names("airplanes") == ["body", "wing", "tail", "engine"]
    assert family_label_names("chairs") == ["back", "seat", "leg", "arm"]
    assert family_label_names("tables") == ["top", "leg"]
    assert family_label_names("cars") == ["body", "wheel"]
    assert family_ground_z("airplanes") == -0.5
    assert all(family_ground_z(f) == -1.0 for f in ["chairs", "tables", "cars"])
    with pytest.raises(ValueError, match="unknown procedural family 'boats'"):
        make_shape("boats", 0, 0)
    with pytest.raises(ValueError, match="index"):
        make_shape("chairs", -1, 0)
    with pytest.raises(ValueError, match="seed"):
        make_shape("chairs", 0, 1.5)


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_deterministic_and_varied(family, shapes):
    p = np.random.default_rng(0).uniform(-1.1, 1.1, (4096, 3)).astype(np.float32)
    again = make_shape(family, 3, SEED)
    assert again.params == shapes[family][3].params
    assert np.array_equal(again.sdf(p), shapes[family][3].sdf(p))
    assert make_shape(family, 3, SEED + 1).params != again.params
    params = [s.params for s in shapes[family]]
    json.dumps(params)  # params go into manifests
    continuous = [k for k, v in params[0].items() if isinstance(v, float)]
    assert len(continuous) >= 6
    for key in continuous[:6]:
        assert len({round(pp[key], 9) for pp in params if key in pp}) > 30, key
    # at least two discrete style choices, each taking more than one value over the collection
    discrete = [k for k, v in params[0].items() if isinstance(v, (str, bool)) and k != "family"]
    varied = [k for k in discrete if len({pp[k] for pp in params}) > 1]
    assert len(varied) >= 2, discrete


@pytest.mark.parametrize("family", FAMILY_NAMES + [RARE])
def test_normalisation_exact_bbox_and_from_samples(family, shapes):
    for shape in shapes[family][:6]:
        lo, hi = shape.bbox
        assert (hi - lo).max() == pytest.approx(2.0, abs=1e-9)
        assert lo[2] == pytest.approx(family_ground_z(_family(family)), abs=1e-9)
        np.testing.assert_allclose((lo + hi)[:2], 0.0, atol=1e-9)
        pts, _, _ = shape.sample_surface(20000, seed=1)
        slo, shi = pts.min(axis=0), pts.max(axis=0)
        assert (shi - slo).max() == pytest.approx(2.0, abs=1e-2)
        assert slo[2] == pytest.approx(family_ground_z(_family(family)), abs=1e-2)
        np.testing.assert_allclose((slo + shi)[:2], 0.0, atol=1e-2)
        # nothing of the shape lies below the ground plane: the SDF is positive just beneath it
        below = np.column_stack([pts[:, 0], pts[:, 1], np.full(len(pts), family_ground_z(_family(family)) - 1e-3)])
        assert shape.sdf(below).min() > 0


@pytest.mark.parametrize("family", FAMILY_NAMES + [RARE])
def test_surface_samples_exact_with_unit_normals_and_labels(family, shapes):
    for shape in shapes[family][:4]:
        pts, normals, labels = shape.sample_surface(4096, seed=3)
        assert pts.shape == (4096, 3) and normals.shape == (4096, 3) and labels.shape == (4096,)
        assert pts.dtype == np.float32 and normals.dtype == np.float32
        assert np.abs(shape.sdf(pts, dtype=np.float64)).max() < 1e-4
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
        # normals are the SDF gradient away from sharp edges and intersection curves
        p64 = pts.astype(np.float64)
        eps = 1e-5
        grad = np.stack(
            [
                (shape.sdf(p64 + eps * e, np.float64) - shape.sdf(p64 - eps * e, np.float64)) / (2 * eps)
                for e in np.eye(3)
            ],
            axis=1,
        )
        assert (np.einsum("ij,ij->i", grad, normals) > 0.99).mean() > 0.95
        # the sampled part is the SDF argmin, so labels() agrees except exactly on part junctions
        assert (shape.labels(pts) == labels).mean() > 0.99
        assert labels.min() >= 0 and labels.max() < len(shape.label_names)
        p2, n2, l2 = shape.sample_surface(4096, seed=3)
        assert np.array_equal(p2, pts) and np.array_equal(l2, labels)
        assert not np.array_equal(shape.sample_surface(4096, seed=4)[0], pts)


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_labels_cover_every_part_name(family, shapes):
    seen = set()
    for shape in shapes[family][:12]:
        seen |= set(np.unique(shape.sample_surface(2048, seed=0)[2]).tolist())
    assert seen == set(range(len(family_label_names(family))))


def test_optional_parts_appear_exactly_when_chosen(shapes):
    engine = family_label_names("airplanes").index("engine")
    counts = set()
    for shape in shapes["airplanes"][:16]:
        has = engine in shape.sample_surface(2048, seed=0)[2]
        assert has == (shape.params["engine_count"] > 0)
        counts.add(shape.params["engine_count"])
    assert counts == {0, 2, 4}
    arm = family_label_names("chairs").index("arm")
    for shape in shapes["chairs"][:16]:
        assert (arm in shape.sample_surface(2048, seed=0)[2]) == shape.params["armrests"]


@pytest.mark.parametrize("family", FAMILY_NAMES + [RARE])
def test_mirror_symmetric_about_x0(family, shapes):
    p = np.random.default_rng(1).uniform(-1.1, 1.1, (8192, 3))
    m = p * [-1.0, 1.0, 1.0]
    for shape in shapes[family][:10]:
        np.testing.assert_allclose(shape.sdf(p, np.float64), shape.sdf(m, np.float64), atol=1e-12)
        assert np.array_equal(shape.labels(p), shape.labels(m))


@pytest.mark.parametrize("family", FAMILY_NAMES + [RARE])
def test_thinnest_feature_resolvable(family, shapes):
    assert min(s.min_feature_size for s in shapes[family]) >= 0.03


def _overlap_components(shape: ProceduralShape, n: int = 1500) -> int:
    """Connected components of the graph 'primitive i's surface dips >= 0.003 into primitive j'."""
    rng = np.random.default_rng(0)
    k = len(shape.parts)
    rows, cols = [], []
    for i, part in enumerate(shape.parts):
        pts, _ = part.primitive.sample_surface(n, rng)
        depth = shape.part_sdfs(shape.to_normalized(pts)).min(axis=1)
        for j in np.flatnonzero(depth < -3e-3):
            if j != i:
                rows.append(i)
                cols.append(j)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(k, k))
    return connected_components(graph, directed=False)[0]


@pytest.mark.parametrize("family", FAMILY_NAMES + [RARE])
def test_no_floating_parts_overlap_graph(family, shapes):
    for shape in shapes[family]:
        assert _overlap_components(shape) == 1, shape.params


def _mesh(shape: ProceduralShape, spacing: float = 2.2 / 95) -> trimesh.Trimesh:
    """Dense marching cubes at the spacing of a 96^3 grid over [-1.1, 1.1]^3, restricted to the bbox."""
    lo, hi = shape.bbox
    axes = [np.arange(a - 2 * spacing, b + 3 * spacing, spacing) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = shape.sdf(grid.reshape(-1, 3).astype(np.float32)).reshape(grid.shape[:3])
    verts, faces, _, _ = marching_cubes(values, 0.0, spacing=(spacing,) * 3)
    mesh = trimesh.Trimesh(verts + [a[0] for a in axes], faces, process=True)
    # grid planes that coincide with flat faces give zero-area triangles that would count as pieces
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    return mesh


@pytest.mark.parametrize("family", FAMILY_NAMES + [RARE])
def test_marching_cubes_mesh_is_one_piece_and_matches_samples(family, shapes):
    for shape in shapes[family][:3]:
        mesh = _mesh(shape)
        assert len(mesh.split(only_watertight=False)) == 1, shape.params
        # Chamfer of 4096-point clouds, each against a dense sample of the other surface so the
        # figure measures the surfaces, not the sampling gaps
        ours, _, _ = shape.sample_surface(100_000, seed=0)
        theirs, _ = trimesh.sample.sample_surface(mesh, 100_000, seed=0)
        d_ab, _ = cKDTree(theirs).query(ours[:4096])
        d_ba, _ = cKDTree(ours).query(theirs[:4096])
        assert d_ab.mean() + d_ba.mean() < 0.02
        # mesh vertices sit on the zero level set up to the grid's interpolation error
        assert np.abs(shape.sdf(mesh.vertices.astype(np.float32))).max() < 0.5 * 2.2 / 95


def test_rare_designs_replace_a_share_and_leave_the_rest_alone(shapes):
    p = np.random.default_rng(0).uniform(-1.1, 1.1, (2048, 3)).astype(np.float32)
    mixed = [make_shape("airplanes", i, SEED, rare_share=0.25) for i in range(40)]
    designs = [s.params["design"] for s in mixed]
    assert 4 <= sum(d != "common" for d in designs) <= 18  # Binomial(40, 0.25): mean 10, sd 2.7
    for common, shape in zip(shapes["airplanes"], mixed):
        if shape.params["design"] == "common":  # the share's own draw leaves the common shapes' geometry as it was
            assert shape.params == common.params and np.array_equal(shape.sdf(p), common.sdf(p))
    assert {s.params["design"] for s in shapes[RARE]} == {"one_off"}
    # where each drawn parameter lands: [lo, hi] of the common range or of the extreme it was given
    measured = {
        "length": lambda p: p["fuselage_length"],
        "span": lambda p: p["wing_span"],
        "radius": lambda p: p["fuselage_radius"] / p["fuselage_length"],
        "wing_chord": lambda p: p["wing_root_chord"] / p["fuselage_length"],
        "wing_taper": lambda p: p["wing_taper"],
        "wing_sweep": lambda p: p["wing_sweep_deg"],
        "wing_pos": lambda p: p["wing_position"],
        "wing_dihedral": lambda p: p["wing_dihedral_deg"],
    }
    combos = set()
    for shape in shapes[RARE]:
        params, extremes = shape.params, dict(e.split() for e in shape.params["extremes"])
        assert len(extremes) == 3
        combos.add(tuple(sorted(shape.params["extremes"])))
        for name, value in measured.items():
            lo, hi = _EXTREME_RANGES[name][extremes[name] == "high"] if name in extremes else _COMMON_RANGES[name]
            assert lo - 1e-9 <= value(params) <= hi + 1e-9, (name, extremes, value(params))
        assert _one_off_fits(params)
    assert len(combos) >= 10  # one-offs: hardly two alike among 12
    assert make_shape("airplanes", 3, SEED, rare_share=1.0).params == shapes[RARE][3].params
    with pytest.raises(ValueError, match="rare_share must be in"):
        make_shape("airplanes", 0, SEED, rare_share=1.5)
    with pytest.raises(ValueError, match="'chairs' has no rare designs"):
        make_shape("chairs", 0, SEED, rare_share=0.1)


def test_mesh_helper_returns_closed_surface():
    shape = make_shape("tables", 0, SEED)
    mesh = shape.mesh(resolution=64)
    assert len(mesh.vertices) > 100
    assert np.abs(shape.sdf(np.asarray(mesh.vertices, dtype=np.float32))).max() < 2.2 / 63
