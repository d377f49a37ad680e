"""Mikado networks in a periodic (Lees--Edwards) cell: generator, stats, CLI, drawing."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from femld.model import Model, ModelError
from femld.networks import draw_network, network_stats, node_layout
from femld.networks.mikado import from_lines, mikado
from femld.networks.periodic import affine_modulus, periodic_modulus
from femld.scene import PeriodicCell, Scene, SimpleShear

ROOT = Path(__file__).resolve().parents[1]

#: the paper's density in a 3 x 3 cell: 20 filaments of length 2.5, elements <= 0.3
PAPER = {"length": 2.5, "box": (3.0, 3.0), "element_size": 0.3, "periodic": True}

#: two filaments one cell long, crossing through the images: a square grid of spacing 3
GRID = [((1.0, -1.0), (1.0, 2.0)), ((-0.5, 2.5), (2.5, 2.5))]


def vertex_points(spec, c) -> np.ndarray:
    by = {f.id: f for f in spec.filaments}
    return np.asarray([by[f].points[by[f].vertex_nodes().index(at)] for f, at in c.nodes], float)[
        :, :2
    ]


def assert_welds_modulo_cell(spec):
    L = np.asarray(spec.periodic.box, float)
    for c in spec.crosslinks:
        p = vertex_points(spec, c)
        f = (p[1:] - p[0]) / L
        assert np.abs(f - np.rint(f)).max() < 1e-9, c


def image_rank(model: Model) -> tuple[int, int]:
    """(number of connected node clusters, rank of the image shifts the first one reaches).

    Independent of the generator: a depth-first lift of the compiled model's element graph
    through its image vectors; an element from node a (seen at image n_a) to node b (n_b)
    puts b at the lift of a plus n_b - n_a.
    """
    ends = model.element_nodes
    img = model.periodic.end_image[:, :, :2]
    adj: dict[int, list[tuple[int, np.ndarray]]] = {}
    for (a, b), (na, nb) in zip(ends, img, strict=True):
        adj.setdefault(int(a), []).append((int(b), nb - na))
        adj.setdefault(int(b), []).append((int(a), na - nb))
    lift: dict[int, np.ndarray] = {}
    clusters, cycles = 0, []
    for root in range(len(model.X)):
        if root in lift:
            continue
        clusters += 1
        lift[root] = np.zeros(2, np.int64)
        stack = [root]
        while stack:
            x = stack.pop()
            for y, jump in adj.get(x, []):
                if y not in lift:
                    lift[y] = lift[x] + jump
                    stack.append(y)
                elif clusters == 1:
                    cycles.append(lift[x] + jump - lift[y])
    rank = np.linalg.matrix_rank(np.asarray(cycles, float)) if cycles else 0
    return clusters, int(rank)


def translated(spec, v) -> object:
    """``spec`` with every filament and the cell origin moved by ``v`` (by hand)."""
    v = np.asarray(v, float)
    fil = [
        f.model_copy(update={"points": (np.asarray(f.points) + v).tolist()}) for f in spec.filaments
    ]
    cell = PeriodicCell(
        box=spec.periodic.box,
        gamma=spec.periodic.gamma,
        origin=(np.asarray(spec.periodic.origin_point) + v).tolist(),
    )
    return spec.model_copy(update={"filaments": fil, "periodic": cell})


# -- generator ------------------------------------------------------------------------------------
def test_periodic_spec_compiles_and_welds_modulo_the_cell():
    spec = mikado(20, seed=3, **PAPER)
    assert spec.periodic == PeriodicCell(box=[3.0, 3.0], gamma=0.0, origin=[0.0, 0.0])
    assert spec.shear is None and not spec.supports
    assert_welds_modulo_cell(spec)
    pts = np.concatenate([np.asarray(f.points) for f in spec.filaments])
    assert pts.min() < 0.0 or pts.max() > 3.0  # unwrapped: filaments reach past the cell
    # not clipped: straight filaments of the drawn length (merged junctions kink them, and
    # move or drop an end, by less than min_segment = 0.014)
    for f in spec.filaments:
        p = np.asarray(f.points)
        d, r = p[-1] - p[0], p - p[0]
        assert np.abs(d[0] * r[:, 1] - d[1] * r[:, 0]).max() < 0.02 * np.linalg.norm(d)
        assert sum(f.segment_lengths()) == pytest.approx(2.5, abs=0.03)
    model = Model.from_spec(spec)
    assert model.periodic is not None and len(model.periodic.pinned) == 1
    stats = network_stats(spec)
    assert len(model.X) == stats.n_nodes and model.n_elements == stats.n_elements
    assert np.array_equal(node_layout(spec)[0], model.X)
    assert image_rank(model) == (1, 2)  # one cluster, connected to its images in x and y


def test_crossings_through_the_images_give_the_exact_square_grid_modulus():
    # the filaments only meet through their images (at (1, 2.5), vertical one shifted by
    # one cell), and each touches its own image end to end: welded there too
    spec = from_lines(GRID, box=(3, 3), periodic=True)
    assert [f.points for f in spec.filaments] == [
        [[1.0, -1.0], [1.0, -0.5], [1.0, 2.0]],
        [[-0.5, 2.5], [1.0, 2.5], [2.5, 2.5]],
    ]
    assert len(spec.crosslinks) == 3
    assert_welds_modulo_cell(spec)
    # affine shear bends every bond with end rotations gamma/2 relative to its chord:
    # U = 2 x 6 EI (gamma/2)^2 / a per cell of area a^2, G0 = 6 EI / a^3
    EI, a = 100.0, 3.0
    assert periodic_modulus(spec) == pytest.approx(6 * EI / a**3, rel=1e-10)
    s = network_stats(spec)
    assert (s.n_filaments, s.n_crosslinks, s.cell, s.area) == (2, 3, (0.0, 0.0, 3.0, 3.0), 9.0)
    assert s.total_length == pytest.approx(6.0)
    assert s.length_density == pytest.approx(6.0 / 9.0)
    assert s.mesh_size == pytest.approx(math.pi / (2 * 6.0 / 9.0))
    assert s.crosslink_density == pytest.approx(3 / 9)
    assert s.connectivity == pytest.approx((4 + 2 + 2) / 3)  # crossing; two self-welds
    assert s.mean_crosslink_spacing == pytest.approx(1.5)


def test_same_seed_same_spec():
    a, b = mikado(60, seed=5, periodic=True), mikado(60, seed=5, periodic=True)
    assert a == b
    assert a != mikado(60, seed=6, periodic=True)
    assert mikado(density=10, box=(2, 3), periodic=True) == mikado(60, box=(2, 3), periodic=True)
    scene = Scene(model=a)
    assert Scene.from_yaml(scene.to_yaml()) == scene


def test_modulus_positive_finite_below_affine_and_invariant_under_translation():
    spec = mikado(20, seed=3, **PAPER)
    G0 = periodic_modulus(spec)
    assert math.isfinite(G0) and 0.0 < G0 < affine_modulus(spec)
    for v in ([0.37, -1.21], [2.9, 5.5]):
        assert periodic_modulus(translated(spec, v)) == pytest.approx(G0, rel=1e-8)
    # moving single filaments by lattice vectors changes nothing either: welds are modulo L
    fil = list(spec.filaments)
    for k, n in ((0, [3.0, 0.0]), (1, [-3.0, 6.0])):
        fil[k] = fil[k].model_copy(update={"points": (np.asarray(fil[k].points) + n).tolist()})
    assert periodic_modulus(spec.model_copy(update={"filaments": fil})) == pytest.approx(
        G0, rel=1e-8
    )


def test_origin_and_gamma_go_into_the_cell():
    spec = mikado(60, box=(-1.0, 2.0, 2.0, 5.0), seed=2, periodic=True, gamma=0.02)
    assert spec.periodic == PeriodicCell(box=[3.0, 3.0], gamma=0.02, origin=[-1.0, 2.0])
    assert_welds_modulo_cell(spec)
    assert network_stats(spec).cell == (-1.0, 2.0, 2.0, 5.0)
    Model.from_spec(spec)


def test_dangling_ends_carry_no_linear_load():
    full = mikado(20, seed=3, **PAPER)
    bare = mikado(20, seed=3, keep_dangling=False, **PAPER)
    xl = {(f, at) for c in bare.crosslinks for f, at in c.nodes}
    for f in bare.filaments:  # every end is welded
        assert (f.id, 0) in xl and (f.id, f.total_elements) in xl
    assert network_stats(bare).total_length < network_stats(full).total_length
    assert periodic_modulus(bare) == pytest.approx(periodic_modulus(full), rel=1e-8)


def test_box_keeps_dangling_arms_on_request():
    hash_ = [((1, -1), (1, 4)), ((2, -1), (2, 4)), ((-1, 1), (4, 1)), ((-1, 2), (4, 2))]
    pruned = from_lines(hash_, box=(3, 3), element_size=0.5)
    kept = from_lines(hash_, box=(3, 3), element_size=0.5, keep_dangling=True)
    assert [f.points for f in pruned.filaments][2] == [[1, 1], [2, 1]]
    assert [f.points for f in kept.filaments][2] == [[0, 1], [1, 1], [2, 1], [3, 1]]
    assert len(kept.crosslinks) == len(pruned.crosslinks) == 4
    assert ("f2", 2) in kept.crosslinks[0].nodes  # the welds move along the longer arm


def test_finite_clusters_are_pruned_and_would_be_under_constrained():
    lines = [*GRID, ((0.2, 0.2), (0.4, 0.5))]  # a loose rod in the cell
    assert [f.id for f in from_lines(lines, box=(3, 3), periodic=True).filaments] == ["f0", "f1"]
    loose = from_lines(lines, box=(3, 3), periodic=True, prune=False)
    with pytest.raises(ModelError, match="under-constrained"):
        Model.from_spec(loose)


def test_strips_and_sparse_cells_are_refused():
    strip = [GRID[0], ((-0.5, 1.0), (2.4, 1.0))]  # the horizontal one does not close
    with pytest.raises(ValueError, match="1 strip"):
        from_lines(strip, box=(3, 3), periodic=True)
    with pytest.raises(ValueError, match="spans the periodic cell"):
        mikado(5, box=(3, 3), periodic=True)
    with pytest.raises(ValueError, match="its own image"):
        from_lines([((0.5, 0.5), (4.5, 0.5))], box=(3, 3), periodic=True)
    with pytest.raises(ValueError, match="shear"):
        mikado(60, periodic=True, shear=SimpleShear(gamma=0.1))
    with pytest.raises(ValueError, match="periodic=True"):
        mikado(60, gamma=0.1)
    with pytest.raises(ValueError, match="2D"):
        mikado(60, periodic=True, dimension=3)


def test_elements_are_capped_at_half_the_cell():
    spec = mikado(30, length=2.5, box=(1.2, 1.6), seed=1, element_size=10.0, periodic=True)
    assert spec.filaments[0].element_size < 0.6
    Model.from_spec(spec)  # refuses elements longer than half the cell


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    W=st.floats(1.5, 4.0),
    H=st.floats(1.5, 4.0),
    poly=st.sampled_from([0.0, 0.5]),
)
def test_periodic_invariants(seed, W, H, poly):
    spec = mikado(
        density=12.0, box=(W, H), seed=seed, polydispersity=poly, periodic=True, element_size=0.2
    )
    assert_welds_modulo_cell(spec)
    for f in spec.filaments:
        seg = np.asarray(f.segment_lengths())
        assert seg.min() >= min(0.01, np.pi / (2 * 12.0) / 20) * (1 - 1e-9)
        assert np.all(seg / np.asarray(f.segment_counts()) <= 0.2 * (1 + 1e-9))
    model = Model.from_spec(spec)
    assert image_rank(model) == (1, 2)
    assert network_stats(spec).area == pytest.approx(W * H)


def test_200_filaments_are_fast():
    import time

    t = time.perf_counter()
    spec = mikado(200, box=(4.0, 4.0), seed=1, periodic=True)
    assert time.perf_counter() - t < 2.0
    assert len(spec.filaments) > 150


# -- CLI ------------------------------------------------------------------------------------------
def test_cli_writes_a_periodic_scene_that_validates(tmp_path, capsys):
    from femld.cli import main

    out = tmp_path / "cell.yaml"
    assert main(["network", "mikado", "--periodic", "--gamma", "0.01", "-o", str(out)]) == 0
    assert "periodic cell 3 x 3" in capsys.readouterr().out
    scene = Scene.from_yaml(out)
    assert scene.model.periodic.gamma == 0.01 and scene.model.shear is None
    assert [o.key for o in scene.observe] == ["stress_xy", "energy"]
    assert main(["validate", str(out)]) == 0
    assert "periodic cell 3x3 (Lees-Edwards, gamma = 0.01)" in capsys.readouterr().out

    hot = tmp_path / "hot.yaml"
    small = ["--filaments", "8", "--box", "2", "2", "--element-size", "0.5"]
    assert main(["network", "mikado", "--periodic", "--kT", "1", *small, "-o", str(hot)]) == 0
    scene = Scene.from_yaml(hot)
    assert [o.key for o in scene.observe] == ["stress_xy", "energy", "stress_xy:zv"]
    assert scene.integrator.type == "metropolis"
    # (`femld validate` would also search the Metropolis step, which takes long)
    from femld.observables import compile_observables

    bound = compile_observables(Model.from_spec(scene.model), scene.observe)
    assert [b.key for b in bound] == ["stress_xy", "energy", "stress_xy:zv"]

    lat = tmp_path / "lat.yaml"
    assert main(["network", "lattice", "--periodic", "-o", str(lat), "--quiet"]) == 0
    assert main(["validate", str(lat)]) == 0
    assert main(["network", "paper", "--periodic", "-o", str(lat), "--quiet"]) == 2


def test_cli_box_scene_is_unchanged_without_periodic(tmp_path):
    from femld.cli import main

    out = tmp_path / "box.yaml"
    assert main(["network", "mikado", "-o", str(out), "--quiet"]) == 0
    scene = Scene.from_yaml(out)
    assert scene.model.periodic is None and scene.model.shear is not None
    assert [o.key for o in scene.observe] == ["shear_force", "shear_stress", "nonaffinity"]
    spec = mikado(20, length=2.5, seed=3, material=scene.model.filaments[0].material)
    assert [f.points for f in scene.model.filaments] == [f.points for f in spec.filaments]


# -- drawing --------------------------------------------------------------------------------------
def test_draw_periodic_unwrapped_and_wrapped():
    pytest.importorskip("matplotlib")
    import io

    from matplotlib.figure import Figure

    spec = mikado(20, seed=3, gamma=0.05, **PAPER)
    model = Model.from_spec(spec)
    X, _ = node_layout(spec)
    x = np.zeros((len(X), 3))
    x[:, 0] = 0.05 * (X[:, 1] - 0.0)  # the affine field, as model.full(0) holds it
    assert np.allclose(model.full(np.zeros(model.n_red)).reshape(-1, 3)[:, 0], x[:, 0])
    fig = Figure()
    ax = draw_network(spec, ax=fig.add_subplot(2, 2, 1))
    assert len(ax.patches) == 1 and len(ax.collections) == 2  # cell, filaments, crosslinks
    assert ax.get_xlim()[0] < 0.0 or ax.get_xlim()[1] > 3.0  # unwrapped reach past the cell
    ax = draw_network(spec, ax=fig.add_subplot(2, 2, 2), wrap=True)
    assert ax.get_xlim() == pytest.approx((-0.06, 3.06))
    dots = ax.collections[-1].get_offsets()
    assert np.all((dots >= 0.0) & (dots <= 3.0))
    # deformed by the affine field, the welded images of one junction are drawn at one point
    # of the sheared lattice: the Lees-Edwards offset comes with the displacement
    ax = draw_network(model, ax=fig.add_subplot(2, 2, 3), x=x, wrap=True)
    dots = np.asarray(ax.collections[-1].get_offsets())
    assert len(ax.collections) == 3  # reference, deformed, crosslinks
    k = 0
    for c in spec.crosslinks:
        d = dots[k : k + len(c.nodes)]
        assert np.abs(d - d[0]).max() < 1e-9
        k += len(c.nodes)
    draw_network(spec, ax=fig.add_subplot(2, 2, 4), x=x.ravel(), scale=3.0)
    fig.savefig(io.BytesIO(), format="png")


def test_g0_example_smoke(tmp_path):
    out = tmp_path / "g0.png"
    p = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "periodic_mikado_g0.py"), "--smoke", "--out", out],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert out.stat().st_size > 10_000
    assert "G0(inf)" in p.stdout and "figure written to" in p.stdout
