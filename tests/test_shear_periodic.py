"""Strain sweeps of periodic (Lees-Edwards) cells: femld shear with model.periodic."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from femld.cli import main
from femld.model import Model, ModelError
from femld.networks.lattice import periodic_triangular_lattice, triangular_lattice_modulus
from femld.networks.shear import athermal_response, linear_modulus, sheared, strain_sweep
from femld.observables import stress_tensor
from femld.scene import IntegratorSpec, Material, RunSpec, Scene, ThermalBath
from femld.static import solve_static

MAT = Material(EI=1.0, EA=100.0)
COROT = {"frame": "corotational"}


def _lattice(**kw):
    return periodic_triangular_lattice(1.0, 4, 4, material=MAT, element_options=COROT, **kw)


def test_sweep_of_a_periodic_lattice_starts_at_its_affine_modulus():
    G = triangular_lattice_modulus(MAT.EA, MAT.EI, 1.0)
    table = strain_sweep(Scene(model=_lattice()), [1e-4, 0.05], thermal=False)
    assert table.G0 == pytest.approx(G, rel=1e-8)
    assert table.H == pytest.approx(4 * math.sqrt(3) / 2)  # the cell's Ly
    tau = table.column("tau_athermal")
    # linear response at 1e-4 (the co-rotational correction is O(gamma) relative)
    assert tau[0] / 1e-4 == pytest.approx(G, rel=1e-3)
    assert np.isnan(table.column("afn_athermal")).all(), "Eq. 19 needs a clamped bottom"


def test_athermal_level_is_the_static_equilibrium_of_the_cell_built_at_that_strain():
    spec = _lattice(jitter=0.1, seed=1)
    gamma = 0.1
    ((g, F, afn, q),) = athermal_response(spec, [gamma])
    direct = Model.from_spec(sheared(spec, gamma))
    x = direct.full(solve_static(direct, tol=1e-11).q[None])
    sigma = float(stress_tensor(direct, x)[0, 0, 1])
    H = direct.periodic.box[1]
    assert F / H**2 == pytest.approx(sigma, rel=1e-8)
    assert g == gamma and math.isnan(afn)


def test_thermal_periodic_sweep_zero_variance_agrees_with_the_plain_average():
    spec = _lattice(jitter=0.1, seed=1, bath=ThermalBath(kT=1e-3, xi=1.0))
    scene = Scene(
        model=spec,
        integrator=IntegratorSpec(type="metropolis", dt=0.01),
        run=RunSpec(t_end=4.0, ensemble=32, sample_every=4, seed=3),
    )
    table = strain_sweep(scene, [0.01, 0.1])
    assert table.meta["estimator"] == "zero-variance" and table.meta["warnings"] == []
    tau, sem = table.column("tau"), table.column("tau_sem")
    zv, zv_sem = table.column("tau_zv"), table.column("tau_zv_sem")
    assert np.all(sem < 2e-3 * np.abs(tau)), f"plain SE {sem} too wide to test against"
    z = np.abs(tau - zv) / np.hypot(sem, zv_sem)
    assert np.all(z < 3.0), f"plain and zero-variance stress differ by {z} combined SE (< 3)"
    assert np.all(zv_sem < 0.1 * sem), "the control variate removes most of the variance"
    assert np.all(table.column("acceptance") > 0.5)


def test_shear_cli_sweeps_a_periodic_scene(tmp_path):
    cell = tmp_path / "cell.yaml"
    assert main(["network", "lattice", "--periodic", "-o", str(cell), "--quiet"]) == 0
    assert "femld shear --athermal-only" in cell.read_text()
    out = tmp_path / "sweep"
    rc = main(["shear", str(cell), "--strains", "1e-3,0.01", "--athermal-only", "--out", str(out)])
    assert rc == 0
    data = json.loads((out / "shear.json").read_text())
    scene = Scene.from_yaml(cell)
    assert data["G0"] == pytest.approx(linear_modulus(scene.model), rel=1e-12)
    for r in data["rows"]:
        assert r["tau_athermal_over_G0"] == pytest.approx(r["gamma"], rel=0.01)


def test_plate_keys_on_a_periodic_cell_are_refused():
    with pytest.raises(ModelError, match="no plate protocol"):
        sheared(_lattice(), 0.1, start="affine")


def test_brownian_rigid_modes_sweep_equals_the_pinned_one():
    # the static part keeps the bath (a Brownian cell compiles only with axial drag) and its
    # equilibria keep the thermal levels' DOFs; the stress does not see the rigid modes
    bath = ThermalBath(kT=1e-3, xi=1.0, xi_axial=1.0)
    spec = _lattice(jitter=0.1, seed=1, bath=bath)
    free = spec.model_copy(
        update={"periodic": spec.periodic.model_copy(update={"rigid_modes": "brownian"})}
    )
    strains = [1e-3, 0.05]
    pinned = strain_sweep(Scene(model=spec), strains, thermal=False)
    brown = strain_sweep(Scene(model=free), strains, thermal=False)
    np.testing.assert_allclose(
        brown.column("tau_athermal"), pinned.column("tau_athermal"), rtol=1e-8
    )
    assert brown.G0 == pytest.approx(pinned.G0, rel=1e-8)
    scene = Scene(
        model=free,
        integrator=IntegratorSpec(type="metropolis", dt=0.01),
        run=RunSpec(t_end=1.0, ensemble=8, sample_every=4, seed=3),
    )
    hot = strain_sweep(scene, [0.01], athermal=False)
    assert np.isfinite(hot.column("tau")).all() and hot.points[0].start == "equilibrium"
