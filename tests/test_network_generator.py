"""Network generators: Mikado networks, user lines, triangular lattices, stats and drawing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from femld.model import Model
from femld.networks import (
    draw_network,
    from_lines,
    mikado,
    network_stats,
    node_layout,
    triangular_lattice,
    triangular_lattice_modulus,
)
from femld.networks.mikado import _draw_lengths
from femld.scene import Clamp, Material, Scene, SimpleShear

HASH = [((1, -1), (1, 4)), ((2, -1), (2, 4)), ((-1, 1), (4, 1)), ((-1, 2), (4, 2))]


def clamped(spec, bottom=0.0, top=None):
    """The spec with every polyline vertex on the bottom/top edge clamped (so it compiles)."""
    ys = [p[1] for f in spec.filaments for p in f.points]
    top = max(ys) if top is None else top
    sup = [
        Clamp(type="clamp", filament=f.id, at=n)
        for f in spec.filaments
        for p, n in zip(f.points, f.vertex_nodes(), strict=True)
        if p[1] in (bottom, top)
    ]
    return spec.model_copy(update={"supports": sup})


def vertex_position(spec, fid, node):
    f = next(f for f in spec.filaments if f.id == fid)
    return f.points[f.vertex_nodes().index(node)]


# -- from_lines ----------------------------------------------------------------------------------
def test_hash_gives_four_welded_crossings():
    spec = from_lines(HASH, box=(3, 3), element_size=0.5)
    pts = {f.id: f.points for f in spec.filaments}
    # clipped at the box; the horizontal arms to the free sides are dangling and pruned
    assert pts == {
        "f0": [[1, 0], [1, 1], [1, 2], [1, 3]],
        "f1": [[2, 0], [2, 1], [2, 2], [2, 3]],
        "f2": [[1, 1], [2, 1]],
        "f3": [[1, 2], [2, 2]],
    }
    assert [f.vertex_nodes() for f in spec.filaments] == [[0, 2, 4, 6]] * 2 + [[0, 2]] * 2
    assert sorted(sorted(c.nodes) for c in spec.crosslinks) == [
        [("f0", 2), ("f2", 0)],
        [("f0", 4), ("f3", 0)],
        [("f1", 2), ("f2", 2)],
        [("f1", 4), ("f3", 2)],
    ]
    assert not spec.supports and spec.bath is None
    model = Model.from_spec(clamped(spec))
    mesh = {m.id: m for m in model.filaments}
    for c in spec.crosslinks:
        shared = {int(mesh[f].nodes[at]) for f, at in c.nodes}
        assert len(shared) == 1
        assert np.allclose(model.X[shared.pop()], vertex_position(spec, *c.nodes[0]))
    assert len(model.X) == 2 * 7 + 2 * 3 - 4


def test_hash_without_pruning_keeps_the_arms():
    spec = from_lines(HASH, box=(3, 3), element_size=0.5, prune=False)
    f2 = next(f for f in spec.filaments if f.id == "f2")
    assert f2.points == [[0, 1], [1, 1], [2, 1], [3, 1]]
    assert f2.vertex_nodes() == [0, 2, 4, 6]
    assert sorted(c.nodes for c in spec.crosslinks)[0] == [("f0", 2), ("f2", 2)]


def test_a_line_that_collapses_into_one_junction_is_dropped():
    tiny = ((0.998, 0.5), (1.002, 0.5))  # both ends within min_segment = 3e-3 of its crossing
    spec = from_lines([tiny, *HASH], box=(3, 3), element_size=0.5)
    assert [f.id for f in spec.filaments] == ["f1", "f2", "f3", "f4"]
    assert spec.filaments[0].points == [[1, 0], [1, 0.5], [1, 1], [1, 2], [1, 3]]
    assert len(spec.crosslinks) == 4  # the vertex it leaves behind is no crosslink


def test_hash_stats():
    s = network_stats(from_lines(HASH, box=(3, 3), element_size=0.5))
    assert (s.n_filaments, s.n_crosslinks, s.n_elements, s.n_nodes) == (4, 4, 16, 16)
    assert s.total_length == pytest.approx(8)
    assert s.mean_segment_length == pytest.approx(1)
    assert s.mean_crosslink_spacing == pytest.approx(1)
    assert s.connectivity == pytest.approx(3)  # T junctions: one filament through, one ending
    assert s.bounds == (1, 0, 2, 3)


def test_collinear_overlap_names_both_lines():
    lines = [((1, 0), (1, 2)), ((1, 1), (1, 3)), ((0, 1.5), (3, 1.5))]
    with pytest.raises(ValueError, match="'a' and 'b' are collinear and overlap"):
        from_lines(lines, box=(3, 3), ids=["a", "b", "c"])


def test_collinear_lines_touching_end_to_end_are_welded():
    spec = from_lines([((1, 0), (1, 1.5)), ((1, 1.5), (1, 3))], box=(3, 3), element_size=1)
    assert [c.nodes for c in spec.crosslinks] == [[("f0", 2), ("f1", 0)]]


def test_no_load_path_raises():
    with pytest.raises(ValueError, match="no filament path connects the bottom"):
        from_lines([((0, 1), (3, 1)), ((1, 0), (1, 2))], box=(3, 3))
    with pytest.raises(ValueError, match="more filaments"):
        mikado(5, seed=0)


def test_nearby_crossings_merge_into_one_junction():
    d = 1e-4  # below the default min_segment of 3e-3
    lines = [((1.5, 0), (1.5, 3)), ((0, 1.5), (3, 1.5)), ((0.5 + d, 0.5), (2.5 + d, 2.5))]
    spec = from_lines(lines, box=(3, 3), element_size=10, prune=False)
    assert len(spec.crosslinks) == 1
    (c,) = spec.crosslinks
    assert sorted(f for f, _ in c.nodes) == ["f0", "f1", "f2"]
    p = [vertex_position(spec, f, at) for f, at in c.nodes]
    assert p[0] == p[1] == p[2]
    assert np.allclose(p[0], [1.5 + d / 3, 1.5 - d / 3])


def test_crossing_near_an_end_drops_the_stub():
    lines = [((1, 0), (1, 3)), ((1 - 1e-4, 2), (3, 2))]
    spec = from_lines(lines, box=(3, 3), element_size=10, prune=False)
    f1 = next(f for f in spec.filaments if f.id == "f1")
    assert f1.points[0] == [1, 2]
    assert spec.crosslinks[0].nodes == [("f0", 1), ("f1", 0)]  # one element per segment


def test_junction_near_the_bottom_moves_onto_the_edge():
    lines = [((1, 0), (1, 3)), ((0.5, 1e-4 - 0.5), (2.5, 1e-4 + 1.5))]
    spec = from_lines(lines, box=(3, 3), element_size=10, prune=False)
    f0 = next(f for f in spec.filaments if f.id == "f0")
    assert f0.points[0] == [1, 0]
    assert ("f0", 0) in spec.crosslinks[0].nodes


def test_material_without_ea_is_refused():
    with pytest.raises(ValueError, match="needs an extensible material"):
        from_lines(HASH, box=(3, 3), material=Material(EI=1.0))


# -- mikado --------------------------------------------------------------------------------------
def test_mikado_is_deterministic_per_seed():
    a, b, c = mikado(80, seed=3), mikado(80, seed=3), mikado(80, seed=4)
    assert a == b
    assert a != c
    assert mikado(density=10, seed=2) == mikado(90, seed=2)
    with pytest.raises(ValueError, match="not both"):
        mikado(10, density=1.0)


def _components_touch_both_edges(spec, H):
    X, nodes = node_layout(spec)
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([np.stack([v[:-1], v[1:]], axis=1) for v in nodes])
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(X), len(X)))
    k, lab = connected_components(g, directed=False)
    for i in range(k):
        y = X[lab == i, 1]
        if not (np.any(y == 0.0) and np.any(y == H)):
            return False
    return True


@settings(max_examples=15)
@given(
    n=st.integers(70, 140),
    seed=st.integers(0, 2**16),
    h=st.floats(0.03, 0.6),
    poly=st.sampled_from([0.0, 0.4]),
    W=st.floats(2.0, 4.0),
)
def test_mikado_invariants(n, seed, h, poly, W):
    H = 3.0
    try:
        spec = mikado(n, seed=seed, element_size=h, polydispersity=poly, box=(W, H))
    except ValueError as e:
        assume("no filament path" not in str(e))
        raise
    xl = {(f, at) for c in spec.crosslinks for f, at in c.nodes}
    for f in spec.filaments:
        p = np.asarray(f.points)
        assert np.all((p >= 0) & (p <= [W, H]))
        seg = np.asarray(f.segment_lengths())
        # merge rule: no two consecutive junctions closer than min_segment (L/100 at most)
        assert seg.min() >= min(0.01, np.pi * W * H / (2 * n) / 20) * (1 - 1e-9)
        assert np.all(seg / np.asarray(f.segment_counts()) <= h * (1 + 1e-9))
        vn = f.vertex_nodes()
        for k in (0, -1):  # no dangling end: welded, or on the bottom/top edge
            assert (f.id, vn[k]) in xl or p[k, 1] in (0.0, H)
    for c in spec.crosslinks:
        pos = [vertex_position(spec, f, at) for f, at in c.nodes]
        assert all(q == pos[0] for q in pos)
    assert _components_touch_both_edges(spec, H)


def test_mikado_compiles_with_clamps_and_welds_every_crosslink():
    spec = mikado(100, seed=1, element_size=0.2)
    stats = network_stats(spec)
    model = Model.from_spec(clamped(spec, top=3.0))
    assert len(model.X) == stats.n_nodes
    assert model.n_elements == stats.n_elements
    X, nodes = node_layout(spec)
    assert np.array_equal(X, model.X)
    for v, m in zip(nodes, model.filaments, strict=True):
        assert np.array_equal(v, m.nodes)


def test_mikado_pieces_and_defaults():
    spec = mikado(120, seed=7)
    assert spec.element == "beam2d" and spec.dimension == 2
    assert spec.filaments[0].material == Material(EI=100, EA=1e6)
    assert spec.filaments[0].element_size == pytest.approx(0.1)
    for f in spec.filaments:
        assert f.id[0] == "f" and f.id[1:].rstrip("abcdefghijklmnopqrstuvwxyz").isdigit()
    s3 = mikado(60, seed=0, dimension=3, shear=SimpleShear(gamma=0.01))
    assert s3.element == "beam3d" and all(p[2] == 0.0 for f in s3.filaments for p in f.points)
    assert (s3.shear.bottom, s3.shear.top, s3.shear.gamma) == (0.0, 3.0, 0.01)
    keep = mikado(60, seed=0, shear=SimpleShear(gamma=0.01, top=2.5)).shear
    assert (keep.bottom, keep.top) == (0.0, 2.5)


def test_length_distributions_have_the_requested_moments():
    rng = np.random.default_rng(0)
    for dist in ("gamma", "lognormal"):
        x = _draw_lengths(rng, 200_000, 1.5, 0.4, dist)
        assert x.mean() == pytest.approx(1.5, rel=0.01)
        assert x.std() / x.mean() == pytest.approx(0.4, rel=0.02)
    with pytest.raises(ValueError, match="gamma"):
        mikado(50, polydispersity=0.2, length_distribution="uniform")


def test_network_round_trips_through_yaml():
    for spec in (mikado(90, seed=5, shear=SimpleShear(gamma=0.02)), triangular_lattice(0.5, 2, 3)):
        scene = Scene(model=spec)
        assert Scene.from_yaml(scene.to_yaml()) == scene


# -- lattice -------------------------------------------------------------------------------------
def test_small_lattice_counts_and_welds():
    a, rows, cols = 0.5, 2, 3
    spec = triangular_lattice(a, rows, cols)
    ids = [f.id for f in spec.filaments]
    assert ids == ["h0", "h1", "h2", "p0", "p1", "p2", "q0", "q1", "q2"]
    # 4 + 3 + 4 lattice points, every one welded (corners join 2 filaments, the rest 3)
    assert len(spec.crosslinks) == 11
    assert sorted(len(c.nodes) for c in spec.crosslinks) == [2] * 4 + [3] * 7
    stats = network_stats(spec)
    assert (stats.n_elements, stats.n_nodes) == (20, 11)
    H = rows * a * math.sqrt(3) / 2
    ys = {p[1] for f in spec.filaments for p in f.points}
    assert min(ys) == 0.0 and max(ys) == pytest.approx(H)
    fine = triangular_lattice(a, rows, cols, element_size=a / 2)
    model = Model.from_spec(clamped(fine))
    assert model.n_elements == 40
    assert len(model.X) == 11 + 20  # lattice points plus one interior node per bond


def _bond_energy(EA, EI, a, gamma, phi, omega):
    eps = gamma * np.cos(phi) * np.sin(phi)
    psi = -gamma * np.sin(phi) ** 2
    return EA * a * eps**2 / 2 + 6 * EI * (omega - psi) ** 2 / a


@given(
    gamma=st.floats(1e-6, 1e-2) | st.floats(-1e-2, -1e-6),
    EA=st.floats(1.0, 1e6),
    EI=st.floats(1e-3, 1e3),
    a=st.floats(0.1, 10.0),
)
def test_lattice_modulus_matches_the_bond_energy_sum(gamma, EA, EI, a):
    phi = np.radians([0.0, 60.0, 120.0])
    U = _bond_energy(EA, EI, a, gamma, phi, -gamma / 2).sum()
    G = U / (math.sqrt(3) / 2 * a**2) / (gamma**2 / 2)
    assert G == pytest.approx(triangular_lattice_modulus(EA, EI, a), rel=1e-10)
    # omega = -gamma/2 is the energy minimum over uniform node rotations
    dU = (_bond_energy(EA, EI, a, gamma, phi, -gamma / 2 + 1e-3 * gamma).sum() - U) / U
    assert dU > 0
    assert _bond_energy(0.0, EI, a, gamma, phi, -gamma / 2 - 1e-3 * gamma).sum() == (
        pytest.approx(_bond_energy(0.0, EI, a, gamma, phi, -gamma / 2 + 1e-3 * gamma).sum())
    )


def test_affine_shear_is_the_bulk_solution_of_the_fe_lattice():
    EA, EI, a, gamma = 1e3, 2.0, 0.7, 1e-3
    spec = triangular_lattice(a, 4, 5, material=Material(EI=EI, EA=EA))
    model = Model.from_spec(clamped(spec))
    x = np.zeros((len(model.X), 3))
    x[:, 0] = gamma * model.X[:, 1]
    x[:, 2] = -gamma / 2
    x = x.ravel()
    K = model.K_full
    # element energies: the per-bond formula with each element's angle
    xe = x[model.dofmap]
    Ke = model.elements.bending_stiffness() + model.elements.axial_stiffness()
    Ue = 0.5 * np.einsum("ei,eij,ej->e", xe, Ke, xe)
    d = model.X[model.element_nodes[:, 1]] - model.X[model.element_nodes[:, 0]]
    phi = np.arctan2(d[:, 1], d[:, 0])
    assert np.allclose(Ue, _bond_energy(EA, EI, a, gamma, phi, -gamma / 2), rtol=1e-9)
    # interior nodes (six bonds) are in equilibrium: the affine state is exact in the bulk
    deg = np.bincount(model.element_nodes.ravel(), minlength=len(model.X))
    r = (K @ x).reshape(-1, 3)
    scale = np.abs(K).max() * np.abs(x).max()
    assert np.sum(deg == 6) == 10
    assert np.abs(r[deg == 6]).max() < 1e-10 * scale
    assert np.abs(r[deg < 6]).max() > 1e-3 * scale  # the edges are not


# -- drawing -------------------------------------------------------------------------------------
def test_draw_network_reference_and_deformed():
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    spec = mikado(90, seed=1, shear=SimpleShear(gamma=0.1))
    X, _ = node_layout(spec)
    fig = Figure()
    ax = draw_network(spec, ax=fig.add_subplot(1, 2, 1))
    assert ax.get_aspect() == 1.0 and len(ax.collections) >= 2
    x = np.zeros((len(X), 3))
    x[:, 0] = 0.1 * X[:, 1]
    ax2 = draw_network(spec, ax=fig.add_subplot(1, 2, 2), x=x, scale=2.0, box=(3, 3))
    assert len(ax2.collections) >= 3  # reference, deformed, crosslinks
    lat = clamped(triangular_lattice(1.0, 2, 3))
    draw_network(Model.from_spec(lat), ax=fig.add_subplot(2, 2, 1), x=x[:11].ravel()[:33])
    import io

    fig.savefig(io.BytesIO(), format="png")
    with pytest.raises(ValueError, match="n_nodes"):
        draw_network(spec, ax=fig.add_subplot(2, 2, 2), x=np.zeros((3, 2)))
