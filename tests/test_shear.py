"""Simple-shear protocol: supports, plate force, modulus, non-affinity, sweeps, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

import femld
from femld.cli import main
from femld.model import ModelError
from femld.networks.shear import (
    athermal_response,
    linear_modulus,
    regime_transitions,
    sheared,
    strain_sweep,
)
from femld.observables import nonaffinity, plate_force
from femld.scene import Filament, Material, ModelSpec, RigidCrosslink, Scene, SimpleShear

MAT = Material(EI=1.0, EA=1e3)


def column(h=0.1, L=1.0, mat=MAT):
    return ModelSpec(
        filaments=[Filament(id="v", points=[[0, 0], [0, L]], element_size=h, material=mat)]
    )


def frame(h=0.1):
    """Two columns joined by a beam at half height: the smallest network with a junction."""
    fils = [
        Filament(id="a", points=[[0, 0], [0, 0.5], [0, 1]], element_size=h, material=MAT),
        Filament(id="b", points=[[1, 0], [1, 0.5], [1, 1]], element_size=h, material=MAT),
        Filament(id="h", points=[[0, 0.5], [1, 0.5]], element_size=h, material=MAT),
    ]
    mid = fils[0].vertex_nodes()[1]
    xl = [
        RigidCrosslink(type="rigid", nodes=[("a", mid), ("h", "start")]),
        RigidCrosslink(type="rigid", nodes=[("b", mid), ("h", "end")]),
    ]
    return ModelSpec(filaments=fils, crosslinks=xl)


def test_protocol_clamps_bottom_and_moves_the_plate():
    model = femld.Model.from_spec(sheared(frame(), 0.02))
    sh = model.shear
    assert np.allclose(model.X[sh.bottom, 1], 0.0) and np.allclose(model.X[sh.top, 1], 1.0)
    assert len(sh.bottom) == 2 and len(sh.top) == 2
    assert sh.height == 1.0 and sh.delta == pytest.approx(0.02)
    x = model.full(model.initial_q()[None])[0]
    nd = model.node_dofs
    # the plate is displaced, the bottom fixed, and the start is the affine field
    assert np.allclose(x[sh.top * nd], 0.02) and np.allclose(x[sh.bottom * nd], 0.0)
    assert np.allclose(x[np.arange(len(model.X)) * nd], 0.02 * model.X[:, 1])
    assert "simple shear (gamma = 0.02)" in model.terms


def test_sway_column_plate_force_is_12EI_delta_over_L3():
    """A clamped-clamped column whose top is moved sideways: F = 12 EI Delta / L^3 (linear)."""
    for L in (1.0, 2.0):
        G0 = linear_modulus(column(L=L))
        # G0 = F / (gamma H^2) with Delta = gamma L, F = 12 EI gamma L / L^3
        assert G0 == pytest.approx(12 * MAT.EI / L**4, rel=1e-10)


def test_linear_modulus_is_the_small_strain_limit_of_the_athermal_response():
    spec = frame()
    G0 = linear_modulus(spec)
    (g, F, afn, _), *_ = athermal_response(spec, [1e-6])
    assert F / (g * 1.0**2) == pytest.approx(G0, rel=1e-5)
    # strain hardening appears at finite strain (stretching of the tilted columns)
    big = athermal_response(spec, [0.05, 0.1])
    assert big[1][1] / (0.1 * G0) > big[0][1] / (0.05 * G0) > 1.0


def test_plate_force_is_the_reaction_of_the_stiffness():
    model = femld.Model.from_spec(sheared(frame(), 1e-3))
    q = np.linalg.solve(model.K.toarray(), -model.P.T @ (model.K_full @ model.x0))
    x = model.P @ q + model.x0
    reaction = (model.K_full @ x)[model.shear.top * model.node_dofs].sum()
    # for tiny strain the nonlinear internal force is the linear one
    assert plate_force(model, x[None])[0] == pytest.approx(reaction, rel=1e-4)


def test_nonaffinity_is_zero_for_affine_and_positive_otherwise():
    model = femld.Model.from_spec(sheared(frame(), 0.01))
    x_aff = model.affine_displacement()
    assert nonaffinity(model, x_aff[None])[0] == pytest.approx(0.0, abs=1e-14)
    (_, _, afn, _), *_ = athermal_response(frame(), [0.01])
    assert 0.0 < afn < 1.0
    model0 = femld.Model.from_spec(sheared(frame(), 0.0))
    assert np.isnan(nonaffinity(model0, x_aff[None])[0])


def test_shear_observables_from_yaml():
    scene = Scene(model=sheared(frame(), 0.01), observe=["shear_force", "shear_stress"])
    scene = Scene.from_yaml(scene.to_yaml())
    q, summary = femld.solve_scene(scene)
    F = summary["observables"]["shear_force"]["mean"]
    assert summary["observables"]["shear_stress"]["mean"] == pytest.approx(F / 1.0**2)
    assert F > 0


def test_strain_sweep_table_thermal_and_athermal():
    spec = frame(h=0.25).model_copy(update={"bath": femld.ThermalBath(kT=1e-3, xi=1.0)})
    scene = Scene(
        model=spec,
        integrator=femld.IntegratorSpec(type="implicit", dt=2e-3, theta=1.0),
        run=femld.RunSpec(t_end=0.1, burn_in=0.02, ensemble=4, seed=3),
    )
    table = strain_sweep(scene, [1e-3, 0.02])
    assert len(table) == 2 and table.G0 == pytest.approx(linear_modulus(spec))
    rows = table.rows()
    assert set(rows[0]) == set(table.COLUMNS)
    for r in rows:
        assert np.isfinite(r["tau"]) and r["tau_sem"] > 0
        assert r["tau_athermal"] == pytest.approx(r["gamma"] * table.G0, rel=0.05)
        assert 0 < r["afn_sem"] < r["afn"], r  # the jackknife over the 4 members
    assert table.to_csv().splitlines()[0] == ",".join(table.COLUMNS)
    tr = regime_transitions(table)
    assert set(tr) == {"I_II", "II_III"}


def test_the_nonaffinity_error_is_the_jackknife_over_members():
    """For Afn of the mean displacement the jackknife SE over members: zero for identical
    members, and for members differing by independent noise it agrees with the spread of Afn
    over independent ensembles (a check of the estimator, 400 ensembles of 8: within 15 %)."""
    from femld.networks.shear import _model, _nonaffinity_with_error

    (_, _, _, q), *_ = athermal_response(frame(h=0.25), [0.01])
    model = _model(frame(h=0.25), 0.01)
    x0 = model.full(q[None])[0]
    _, se0 = _nonaffinity_with_error(model, np.repeat(x0[None], 5, axis=0))
    assert se0 == 0.0
    rng = np.random.default_rng(3)
    scale = 0.02 * np.abs(x0).max()
    est, ses = [], []
    for _ in range(400):
        members = x0 + scale * rng.standard_normal((8, len(x0)))
        a, se = _nonaffinity_with_error(model, members)
        est.append(a)
        ses.append(se)
    spread = np.std(est, ddof=1)
    assert abs(np.mean(ses) / spread - 1) < 0.15, (np.mean(ses), spread)


def test_shear_cli_writes_csv_and_json(tmp_path):
    scene = Scene(model=frame(h=0.25))
    path = tmp_path / "net.yaml"
    path.write_text(scene.to_yaml())
    rc = main(
        ["shear", str(path), "--strains", "1e-3:1e-1:3", "--athermal-only", "--out", str(tmp_path)]
    )
    assert rc == 0
    data = json.loads((tmp_path / "shear.json").read_text())
    assert [round(r["gamma"], 6) for r in data["rows"]] == [0.001, 0.01, 0.1]
    assert (tmp_path / "shear.csv").read_text().startswith("gamma,tau,tau_sem,afn")


def test_bad_strain_list_is_rejected(tmp_path, capsys):
    path = tmp_path / "net.yaml"
    path.write_text(Scene(model=frame(h=0.25)).to_yaml())
    assert main(["shear", str(path), "--strains", "0.1:0.01:3", "--out", str(tmp_path)]) == 2
    assert "lo:hi:n" in capsys.readouterr().err


def test_no_load_path_is_named():
    fils = [
        Filament(id="low", points=[[0, 0], [0, 0.4]], element_size=0.2, material=MAT),
        Filament(id="high", points=[[1, 0.6], [1, 1]], element_size=0.2, material=MAT),
    ]
    with pytest.raises(ModelError, match="no load path"):
        femld.Model.from_spec(ModelSpec(filaments=fils, shear=SimpleShear(gamma=0.01)))


def test_floating_cluster_is_named():
    fils = [
        Filament(id="col", points=[[0, 0], [0, 1]], element_size=0.2, material=MAT),
        Filament(id="loose", points=[[0.5, 0.3], [0.8, 0.6]], element_size=0.2, material=MAT),
    ]
    with pytest.raises(ModelError, match="'loose'.*float free"):
        femld.Model.from_spec(ModelSpec(filaments=fils, shear=SimpleShear(gamma=0.01)))


def test_shear_edge_without_nodes_is_named():
    spec = ModelSpec(
        filaments=column().filaments, shear=SimpleShear(gamma=0.01, bottom=-0.5, top=1.0)
    )
    with pytest.raises(ModelError, match="no node lies on the bottom edge"):
        femld.Model.from_spec(spec)


def test_shear_observable_without_shear_is_named():
    scene = Scene(
        model=column().model_copy(
            update={"supports": [femld.Clamp(type="clamp", filament="v", at="start")]}
        ),
        observe=["shear_force"],
    )
    with pytest.raises(ModelError, match="simple-shear observable"):
        femld.solve_scene(scene)


def test_network_without_supports_names_its_rigid_modes(tmp_path, capsys):
    path = tmp_path / "free.yaml"
    path.write_text(Scene(model=frame(h=0.25)).to_yaml())
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "under-constrained" in err and "translation along" in err and "Traceback" not in err


def test_conflicting_support_on_a_shear_edge_is_rejected():
    spec = sheared(column(), 0.01).model_copy(
        update={"supports": [femld.Hinge(type="hinge", filament="v", at="start")]}
    )
    with pytest.raises(ModelError, match="shear protocol supports its edges itself"):
        femld.Model.from_spec(spec)


def test_lattice_modulus_matches_the_affine_bulk_value():
    """Triangular lattice of welded beams: G = (sqrt 3 / 4)(EA/a + 12 EI/a^3) in the bulk.

    The free lateral sides carry no shear stress over a zone of width ~H, so the measured
    ``F / (gamma W)`` falls short by ``O(H/W)``; a linear fit in ``H/W`` over W = 32..128
    removes that.  What remains is the bending layer at the clamped plates, which lock the node
    rotation that the bulk takes (``-gamma/2``): ``O(12 EI / (EA a^2)) = 1.2 %`` of the
    stiffness here, times a layer fraction ~0.3; the tolerance 1 % bounds both.
    """
    from femld.networks import triangular_lattice, triangular_lattice_modulus

    mat = Material(EI=1e-3, EA=1.0)
    G_bulk = triangular_lattice_modulus(mat.EA, mat.EI, 1.0)
    x, y = [], []
    for cols in (16, 32, 64, 128):
        spec = triangular_lattice(spacing=1.0, rows=4, cols=cols, material=mat)
        model = femld.Model.from_spec(sheared(spec, 0.0))
        H, W = model.shear.height, model.shear.width
        x.append(H / W)
        y.append(linear_modulus(spec) * H**2 / W / G_bulk)
    assert np.all(np.diff(y) > 0), f"finite-width moduli must approach the bulk value: {y}"
    slope, intercept = np.polyfit(x[1:], y[1:], 1)
    assert abs(intercept - 1.0) < 0.01, (intercept, y)
    assert -0.4 < slope < -0.1  # the free-edge deficit, ~0.25 H/W


def test_network_cli_writes_scenes_that_run(tmp_path, capsys):
    """``femld network`` writes scenes that ``femld validate`` and ``femld shear`` accept."""
    lat = tmp_path / "lattice.yaml"
    assert main(["network", "lattice", "--rows", "2", "--cols", "3", "-o", str(lat)]) == 0
    assert main(["validate", str(lat)]) == 0
    out = tmp_path / "lat"
    assert (
        main(
            [
                "shear",
                str(lat),
                "--strains",
                "1e-3,1e-2",
                "--athermal-only",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    assert (out / "shear.csv").exists()
    mik = tmp_path / "mikado.yaml"
    assert main(["network", "mikado", "--seed", "3", "--kT", "1", "-o", str(mik)]) == 0
    scene = Scene.from_yaml(mik)
    assert scene.model.bath.kT == 1.0 and scene.model.element_options["frame"] == "corotational"
    paper = tmp_path / "paper.yaml"
    assert main(["network", "paper", "--gamma", "0.01", "-o", str(paper)]) == 0
    assert Scene.from_yaml(paper).model.shear.gamma == 0.01
    assert "crosslinks" in capsys.readouterr().out


def test_rigid_rotation_of_a_whole_network_costs_no_energy_with_corotational_beams():
    """Rotating a crosslinked Mikado network rigidly by 40 degrees: zero energy and force in
    the co-rotational frame (the fixed frame would stretch every filament)."""
    from femld.networks import mikado

    spec = mikado(
        20,
        length=2.5,
        box=(3, 3),
        seed=3,
        element_size=0.3,
        element_options={"frame": "corotational"},
    )
    spec = spec.model_copy(
        update={"supports": [femld.Hinge(type="hinge", filament=spec.filaments[0].id, at=0)]}
    )
    with pytest.raises(ModelError):  # one hinge leaves the rotation about it free: named
        femld.Model.from_spec(spec)
    from femld.networks.draw import node_layout

    X, _ = node_layout(spec)
    model_spec = sheared(spec.model_copy(update={"supports": []}), 0.0)
    model = femld.Model.from_spec(model_spec)
    a = np.deg2rad(40.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    u = (model.X @ R.T) - model.X
    x = np.zeros(model.n_full)
    nd = model.node_dofs
    x[np.arange(len(model.X)) * nd] = u[:, 0]
    x[np.arange(len(model.X)) * nd + 1] = u[:, 1]
    x[np.arange(len(model.X)) * nd + 2] = a
    xe = model.element_dofs(x[None])
    scale = float(np.max(model.elements.EA))
    assert np.abs(model.elements.energy(xe)).max() < 1e-18 * scale
    assert np.abs(model.elements.internal_force(xe)).max() < 1e-9 * scale
    fixed = femld.Model.from_spec(
        model_spec.model_copy(update={"element_options": {"frame": "fixed"}})
    )
    assert fixed.elements.energy(fixed.element_dofs(x[None])).sum() > 1.0
    assert len(X) == len(model.X)


def test_athermal_response_leaves_saddles_for_stable_equilibria():
    """A filament across the box from (1, 0) to (0, 1) is compressed by positive shear.  Beyond
    its Euler strain (4 pi^2 EI / (EA L^2) = 2e-3 here) the straight state that Newton finds
    from the affine start is a saddle; the sweep must return the buckled minimum: lower
    energy, a positive definite tangent, and a plate force below the straight strut's."""
    from femld.assembly import tangent_stiffness, total_energy
    from femld.networks.shear import _model as sheared_model
    from femld.static import solve_static

    mat = Material(EI=1.0, EA=1e4)
    spec = ModelSpec(
        filaments=[Filament(id="d", points=[[1, 0], [0, 1]], element_size=0.1, material=mat)],
        element_options={"frame": "corotational"},
    )
    gamma = 0.02
    model = sheared_model(spec, gamma)
    straight = solve_static(model).q
    K = tangent_stiffness(model, straight).toarray()
    assert np.linalg.eigvalsh(0.5 * (K + K.T))[0] < 0, "the straight strut should be a saddle"
    ((_, F, _, q),) = athermal_response(spec, [gamma])
    K = tangent_stiffness(model, q).toarray()
    assert np.linalg.eigvalsh(0.5 * (K + K.T))[0] > 0
    E = total_energy(model, np.stack([straight, q]))
    assert E[1] < E[0]
    F_straight = plate_force(model, model.full(straight[None]))[0]
    assert abs(F) < abs(F_straight)


def test_linear_modulus_of_a_compiled_model_without_shear_adds_the_protocol():
    """A compiled model without ``model.shear`` gets the protocol added, which here clashes
    with the model's own clamps: a named ModelError, not an AttributeError."""
    spec = column().model_copy(
        update={
            "supports": [
                femld.Clamp(type="clamp", filament="v", at="start"),
                femld.Clamp(type="clamp", filament="v", at="end"),
            ]
        }
    )
    with pytest.raises(ModelError, match="shear protocol supports its edges itself"):
        linear_modulus(femld.Model.from_spec(spec))


def test_a_generated_thermal_scene_says_what_its_sampler_will_accept(tmp_path, capsys):
    """`femld network --kT` runs a short Metropolis pilot at the dt it writes: the header says
    what it accepted, and a low value (the dense periodic cell at the paper's dt: about 0.07)
    is warned about before anyone runs the scene; the paper's box (about 0.3) is not."""
    cell, box = tmp_path / "cell.yaml", tmp_path / "box.yaml"
    assert main(["network", "mikado", "--periodic", "--kT", "1", "-o", str(cell), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "accepted 0.0" in err and "hardly move" in err and "femld validate" in err, err
    assert "a short pilot at this dt accepted 0.0" in cell.read_text()
    assert main(["network", "paper", "--kT", "1", "-o", str(box), "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err
    head = box.read_text().split("model:")[0]
    acc = float(head.split("accepted ")[1].split()[0])
    assert 0.2 <= acc < 0.6, head
