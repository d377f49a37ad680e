"""3D random networks in a periodic cube (femld.networks.random3d).

The small test networks hold 100 to 140 filaments of length 1 in a cube of edge 1.5 (about
1700 elements); they compile in about a second.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from femld.model import Model, mesh_nodes
from femld.networks import (
    draw_network_3d,
    from_lines_3d,
    network_stats_3d,
    random_network_3d,
)
from femld.networks.periodic import periodic_modulus
from femld.networks.random3d import closest_points
from femld.periodic import nearest_image

SMALL = dict(density=40.0, box=1.5, capture_distance=0.06, seed=2)
CAPTURE = SMALL["capture_distance"]


@pytest.fixture(scope="module")
def welded():
    return random_network_3d(crosslink="rigid", report=True, **SMALL)


@pytest.fixture(scope="module")
def sprung():
    return random_network_3d(crosslink="spring", k=1e3, k_bend=1.0, report=True, **SMALL)


def _node_position(spec, fid, at):
    f = next(f for f in spec.filaments if f.id == fid)
    X = mesh_nodes(f)
    return X[0 if at == "start" else -1 if at == "end" else int(at)]


# -- geometry ------------------------------------------------------------------------------------
def test_closest_points_match_a_brute_force_search():
    rng = np.random.default_rng(0)
    n = 60
    a0, a1, b0, b1 = (rng.standard_normal((n, 3)) for _ in range(4))
    b1[:5] = b0[:5] + (a1[:5] - a0[:5]) * 0.7  # parallel pairs
    s, t, d = closest_points(a0, a1, b0, b1)
    g = np.linspace(0, 1, 201)
    for k in range(n):
        pa = a0[k] + g[:, None] * (a1[k] - a0[k])
        pb = b0[k] + g[:, None] * (b1[k] - b0[k])
        brute = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=2))
        assert d[k] <= brute + 1e-12
        assert d[k] > brute - 2e-2  # the grid is 1/200 of the segment
        pk = a0[k] + s[k] * (a1[k] - a0[k]) - b0[k] - t[k] * (b1[k] - b0[k])
        assert abs(np.linalg.norm(pk) - d[k]) < 1e-12
    assert np.all((0 <= s) & (s <= 1) & (0 <= t) & (t <= 1))


def test_periodic_candidate_search_finds_every_close_approach():
    """The KD-tree search misses no pair (periodic images included) that a brute-force check
    of every pair against its 27 nearest images finds; filaments of length 1 in a cell of 1.5
    approach several images of one another, and a longer one its own."""
    from femld.networks.random3d import _candidates

    rng = np.random.default_rng(3)
    n, box, cut = 80, np.full(3, 1.5), 0.08
    c = rng.random((n, 3)) * box
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    a, b = c - 0.5 * d, c + 0.5 * d
    # one filament of length 2 nearly along x passes 0.037 from its own image
    a[0], b[0] = (0.1, 0.7, 0.7), (2.1, 0.75, 0.7)
    found = {tuple(r) for r in _candidates(a, b, np.zeros(3), box, cut, np.ones(n, bool))}
    shifts = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)])
    i, j, k = np.meshgrid(np.arange(n), np.arange(n), np.arange(27), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    sh = shifts[k]
    keep = (i < j) | (
        (i == j)
        & (
            (sh[:, 0] > 0)
            | ((sh[:, 0] == 0) & (sh[:, 1] > 0))
            | ((sh[:, 0] == 0) & (sh[:, 1] == 0) & (sh[:, 2] > 0))
        )
    )
    i, j, sh = i[keep], j[keep], sh[keep]
    _, _, dist = closest_points(a[i], b[i], a[j] - sh * box, b[j] - sh * box)
    close = dist < cut
    rows = np.column_stack([i[close], j[close], sh[close]])
    brute = {tuple(int(v) for v in r) for r in rows}
    assert len(brute) > 100 and (0, 0, 1, 0, 0) in brute
    assert brute <= found


def test_same_seed_gives_the_same_spec_and_another_seed_another():
    a = random_network_3d(crosslink="rigid", **SMALL)
    b = random_network_3d(crosslink="rigid", **SMALL)
    assert a == b
    c = random_network_3d(crosslink="rigid", **{**SMALL, "seed": 3})
    assert c != a


def test_orientations_are_isotropic():
    # springs leave the filaments straight; the kept cluster is isotropic by symmetry
    spec = random_network_3d(
        n_filaments=2000, box=3.0, capture_distance=0.05, seed=1, crosslink="spring"
    )
    t = np.array([np.subtract(f.points[-1], f.points[0]) for f in spec.filaments])
    t /= np.linalg.norm(t, axis=1)[:, None]
    Q = t.T @ t / len(t)  # <t t> = I / 3 for the uniform distribution on the sphere
    assert np.abs(Q - np.eye(3) / 3).max() < 0.03
    assert abs(np.mean(np.abs(t[:, 2])) - 0.5) < 0.03  # |cos| is uniform on [0, 1]


def test_rigid_crosslinks_weld_coinciding_nodes_modulo_the_cell(welded):
    spec, rep = welded
    box = np.asarray(spec.periodic.lengths)
    assert rep.n_crosslinks == len(spec.crosslinks) > 100
    for c in spec.crosslinks:
        assert c.type == "rigid"
        X = [_node_position(spec, f, at) for f, at in c.nodes]
        for x in X[1:]:
            assert np.linalg.norm(nearest_image(x - X[0], box)) < 1e-12
        assert len(c.nodes) >= 2


def test_spring_crosslinks_are_shorter_than_the_capture_distance(sprung):
    spec, rep = sprung
    box = np.asarray(spec.periodic.lengths)
    assert rep.n_crosslinks == len(spec.crosslinks) > 100
    for c in spec.crosslinks:
        assert c.type == "spring" and c.rest_length is None and c.k == 1e3 and c.k_bend == 1.0
        a, b = (_node_position(spec, f, at) for f, at in c.nodes)
        assert 0 < np.linalg.norm(nearest_image(b - a, box)) <= CAPTURE


def test_welded_vertices_stay_near_the_drawn_lines_and_segments_are_not_degenerate():
    rng = np.random.default_rng(5)
    n, box = 150, 1.5
    c = rng.random((n, 3)) * box
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    lines = np.stack([c - 0.5 * d, c + 0.5 * d], axis=1)
    h, min_seg = 0.1, 0.01
    spec = from_lines_3d(
        lines, box=box, capture_distance=CAPTURE, element_size=h, min_segment=min_seg
    )
    for f in spec.filaments:
        k = int(f.id[1:])
        p = np.asarray(f.points)
        a, t = lines[k, 0], d[k]
        off = (p - a) - np.outer((p - a) @ t, t)
        # a vertex moves by half a capture distance, or more when it joins a junction
        assert np.linalg.norm(off, axis=1).max() <= 1.5 * CAPTURE + min_seg
        assert np.min(f.segment_lengths()) >= min_seg
        el = np.divide(f.segment_lengths(), f.segment_counts())
        assert el.max() <= h + 1e-12
        assert np.all(np.diff((p - a) @ t) > 0)  # vertices keep their order along the line


# -- compile, cluster, modulus -------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["rigid", "spring"])
def test_network_compiles_is_one_cluster_and_has_a_positive_modulus(kind, welded, sprung):
    spec, rep = welded if kind == "rigid" else sprung
    assert rep.n_kept + rep.n_dropped == rep.n_drawn == round(40 * 1.5**3)
    assert len(spec.filaments) == rep.n_kept and rep.n_percolating >= 1
    m = Model.from_spec(spec)
    assert len(m.components()) == 1
    assert len(m.periodic.pinned) == 1
    if kind == "spring":
        assert len(m.linker_elements) == len(spec.crosslinks)
    G0 = periodic_modulus(m)
    print(f"{kind}: {m.n_elements} elements, G0 = {G0:.6g}")
    assert math.isfinite(G0) and G0 > 0


def test_central_springs_leave_a_sparse_network_floppy(welded):
    """Freely hinged central springs at ~5 per filament are below the Maxwell count (about 10
    per filament): the modulus is zero up to rounding."""
    spec = random_network_3d(crosslink="spring", k=1e3, k_bend=0.0, **SMALL)
    G_central = periodic_modulus(spec)
    G_welded = periodic_modulus(welded[0])
    assert abs(G_central) < 1e-6 * G_welded


def test_no_percolating_cluster_raises():
    with pytest.raises(ValueError, match="own periodic images"):
        random_network_3d(n_filaments=20, box=2.0, seed=0)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="rigid' or 'spring"):
        random_network_3d(crosslink="glue", **SMALL)
    with pytest.raises(ValueError, match="twice element_size"):
        random_network_3d(element_size=0.8, **SMALL)
    with pytest.raises(ValueError, match="quarter of the box"):
        random_network_3d(**{**SMALL, "capture_distance": 0.5})
    with pytest.raises(ValueError, match="not both"):
        random_network_3d(10, density=3.0)
    with pytest.raises(ValueError, match="box"):
        random_network_3d(box=(1.0, 2.0))


@pytest.mark.parametrize("kind", ["rigid", "spring"])
def test_a_filament_longer_than_the_cell_is_crosslinked_to_its_own_image(kind):
    line = ((0.1, 0.7, 0.7), (2.1, 0.75, 0.7))  # 0.037 from its image one cell along x
    spec, rep = from_lines_3d(
        [line],
        box=1.5,
        capture_distance=0.08,
        crosslink=kind,
        element_size=0.3,
        percolating_only=False,
        report=True,
    )
    assert rep.n_contacts == rep.n_crosslinks == 1 and rep.n_percolating == 0
    (c,) = spec.crosslinks
    (fa, na), (fb, nb) = c.nodes
    assert fa == fb == "f0" and na != nb
    d = nearest_image(_node_position(spec, fb, nb) - _node_position(spec, fa, na), 1.5)
    if kind == "rigid":
        assert np.linalg.norm(d) < 1e-12
    else:
        assert 0 < np.linalg.norm(d) <= 0.08


def test_long_polydisperse_filaments_compile():
    """Exponentially distributed lengths, some longer than the cell."""
    spec, rep = random_network_3d(
        density=8.0,
        box=2.0,
        length=1.5,
        polydispersity=1.0,
        capture_distance=0.08,
        element_size=0.25,
        seed=4,
        report=True,
    )
    assert max(sum(f.segment_lengths()) for f in spec.filaments) > 2.0
    m = Model.from_spec(spec)
    assert periodic_modulus(m) > 0


# -- statistics ----------------------------------------------------------------------------------
# three filaments in a cube of edge 4: f0 along x (y = z = 1), f1 along y (x = 1, z = 1.04), f2
# along (-1, 1, 0) at z = 1.03; contacts f0-f1 at (1, 1) (gap 0.04), f0-f2 at x = 2.5 (0.03),
# f1-f2 at y = 2.5 (0.01)
THREE = [
    ((0.5, 1.0, 1.0), (3.5, 1.0, 1.0)),
    ((1.0, 0.5, 1.04), (1.0, 3.5, 1.04)),
    ((3.0, 0.5, 1.03), (0.5, 3.0, 1.03)),
]


@pytest.mark.parametrize("kind", ["spring", "rigid"])
def test_stats_match_a_hand_count_of_three_filaments(kind):
    spec, rep = from_lines_3d(
        THREE,
        box=4.0,
        capture_distance=0.05,
        crosslink=kind,
        element_size=0.5,
        percolating_only=False,
        report=True,
    )
    assert rep.n_contacts == 3 and rep.n_crosslinks == 3 and rep.n_dropped == 0
    assert rep.n_percolating == 0 and rep.n_clusters == 1  # a triangle does not wind
    st = network_stats_3d(spec)
    assert (st.n_filaments, st.n_crosslinks) == (3, 3)
    assert st.crosslinks_per_filament == 2.0  # each filament carries two of the three
    assert st.connectivity == 4.0  # every crosslink joins two filaments passing through
    assert st.volume == 64.0
    if kind == "spring":
        assert (st.n_springs, st.n_welds) == (3, 0)
        total = 3 + 3 + 2.5 * math.sqrt(2)
        spacing = (1.5 + 1.5 + 1.5 * math.sqrt(2)) / 3  # straight filaments
        n_nodes = sum(f.total_elements + 1 for f in spec.filaments)
    else:
        assert (st.n_springs, st.n_welds) == (0, 3)
        # contact points moved to the midpoints: (1, 1, 1.02), (2.5, 1, 1.015), (1, 2.5, 1.035)
        A, B, C = np.array([1, 1, 1.02]), np.array([2.5, 1, 1.015]), np.array([1, 2.5, 1.035])
        f0 = [np.array([0.5, 1, 1]), A, B, np.array([3.5, 1, 1])]
        f1 = [np.array([1, 0.5, 1.04]), A, C, np.array([1, 3.5, 1.04])]
        f2 = [np.array([3, 0.5, 1.03]), B, C, np.array([0.5, 3, 1.03])]
        for f, pts in zip(spec.filaments, (f0, f1, f2), strict=True):
            np.testing.assert_allclose(f.points, pts, atol=1e-12)
        polys = [f0, f1, f2]
        total = sum(np.linalg.norm(p[k + 1] - p[k]) for p in polys for k in range(3))
        spacing = (np.linalg.norm(B - A) + np.linalg.norm(C - A) + np.linalg.norm(C - B)) / 3
        n_nodes = sum(f.total_elements + 1 for f in spec.filaments) - 3
    assert st.n_nodes == n_nodes
    assert abs(st.total_length - total) < 1e-12
    assert abs(st.length_density - total / 64) < 1e-12
    assert abs(st.mesh_size - math.sqrt(3 / (total / 64))) < 1e-12
    assert abs(st.mean_crosslink_spacing - spacing) < 1e-12
    assert "mesh_size" in "\n".join(st.lines())


def test_stats_of_a_generated_network_are_consistent(welded):
    spec, _ = welded
    st = network_stats_3d(spec)
    assert st.n_nodes == Model.from_spec(spec).X.shape[0]
    assert 3.0 < st.connectivity <= 4.0 + 1e-9  # ends lower it, junctions of 3 raise it
    assert st.mean_crosslink_spacing < 0.5
    assert abs(st.length_density * st.volume - st.total_length) < 1e-9


# -- drawing and speed -------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["rigid", "spring"])
def test_drawing_layout_numbers_nodes_as_the_model(kind, welded, sprung):
    from femld.networks.draw import _layout

    spec = (welded if kind == "rigid" else sprung)[0]
    m = Model.from_spec(spec)
    Xs, nodes, n_nodes, Xn = _layout(spec)
    assert n_nodes == len(m.X)
    for v, fm in zip(nodes, m.filaments, strict=True):
        assert np.array_equal(v, fm.nodes)
    np.testing.assert_array_equal(Xn, m.X)


def test_draw_network_3d(tmp_path, welded, sprung):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec, _ = welded
    m = Model.from_spec(spec)
    rng = np.random.default_rng(0)
    x = 1e-3 * rng.standard_normal((len(m.X), m.node_dofs))
    fig = plt.figure()
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    draw_network_3d(m, ax=ax, displacement=x, scale=10)
    ax2 = draw_network_3d(sprung[0], ax=fig.add_subplot(1, 2, 2, projection="3d"), wrap=False)
    assert ax2.name == "3d"
    out = tmp_path / "n3d.png"
    fig.savefig(out)
    plt.close(fig)
    assert out.stat().st_size > 10_000
    with pytest.raises(ValueError, match="n_nodes"):
        draw_network_3d(spec, displacement=np.zeros((3, 6)))


def test_generator_is_fast_on_ten_thousand_elements():
    t0 = time.perf_counter()
    spec, rep = random_network_3d(density=50.0, box=2.5, crosslink="rigid", seed=0, report=True)
    dt = time.perf_counter() - t0
    st = network_stats_3d(spec)
    print(
        f"\n{rep.n_drawn} filaments, {st.n_elements} elements, {st.n_crosslinks} crosslinks "
        f"generated in {dt:.2f} s"
    )
    assert st.n_elements > 8000


def test_example_script_runs(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "network3d.py"
    out = tmp_path / "n3d.png"
    p = subprocess.run(
        [sys.executable, str(script), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert out.stat().st_size > 10_000
    assert p.stdout.count("G0 = ") == 2 and "mesh_size" in p.stdout
