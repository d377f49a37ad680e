"""Viscoelastic moduli: oscillatory shear against the exact zero-temperature spectrum, its
low-frequency limits, Green--Kubo against oscillatory shear (fluctuation-dissipation), the
command line and its bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from femld.cli import main as femld_cli
from femld.model import ModelError
from femld.networks.lattice import periodic_triangular_lattice
from femld.networks.periodic import linear_spectrum, periodic_modulus
from femld.networks.rheology import COLUMNS, green_kubo_moduli, oscillatory_moduli
from femld.scene import Material, Scene, ThermalBath

MAT = Material(EI=0.01, EA=10.0)


def lattice_scene(bath=None, integrator=None, run=None, **kw):
    spec = periodic_triangular_lattice(
        1.0, 3, 4, material=MAT, jitter=0.25, seed=1, bath=bath, **kw
    )
    d = {"model": spec.model_dump()}
    d["integrator"] = integrator or {"type": "implicit", "dt": 0.001, "theta": 0.5}
    if run is not None:
        d["run"] = run
    return Scene.model_validate(d)


def test_zero_temperature_oscillatory_moduli_match_the_exact_spectrum():
    sc = lattice_scene()
    m = sc.compile()
    w = [0.3, 3.0, 30.0]
    tab = oscillatory_moduli(sc, w, amplitude=1e-4, cycles=2, transient=2, steps_per_cycle=200)
    ex = linear_spectrum(m, w)
    for r, e in zip(tab.rows(), ex, strict=True):
        # theta = 1/2: O((2 pi / N)^2) = 1e-3 in the steady response, plus O(amplitude) ~ 1e-4
        assert abs(r["G_storage"] / e.real - 1) < 1e-3, (r, e)
        assert abs(r["G_loss"] / e.imag - 1) < 2e-3, (r, e)
        assert r["G_storage_sem"] == 0.0 and r["method"] == "oscillatory"


def test_low_frequency_limits_storage_to_G0_and_loss_linear_in_omega():
    sc = lattice_scene()
    G0 = periodic_modulus(sc.compile())
    w = np.array([1e-3, 1e-2])
    tab = oscillatory_moduli(sc, w, amplitude=1e-4, cycles=1, transient=1, steps_per_cycle=100)
    Gp = np.array(tab.G_storage)
    Gpp = np.array(tab.G_loss)
    assert np.all(np.abs(Gp / G0 - 1) < 0.01), (Gp, G0)
    slope = math.log(Gpp[1] / Gpp[0]) / math.log(10.0)
    assert abs(slope - 1) < 0.02, slope


@pytest.mark.validate
def test_green_kubo_agrees_with_oscillatory_shear_within_3_se():
    """FDT consistency on a thermal 36-element periodic network (kT = 1e-3): Green-Kubo from
    the exact sampler's equilibrium fluctuations and oscillatory shear (implicit, 16 members)
    agree at three frequencies within 3 combined standard errors; both error bars are capped
    so that a noisy estimate cannot pass."""
    bath = ThermalBath(kT=1e-3, xi=1.0, noise="consistent")
    w = [1.0, 10.0, 30.0]
    gk = green_kubo_moduli(
        lattice_scene(
            bath, {"type": "metropolis", "dt": 0.002}, {"t_end": 8.0, "ensemble": 16, "seed": 3}
        ),
        w,
        t_max=1.0,
    )
    osc = oscillatory_moduli(
        lattice_scene(
            bath,
            {"type": "implicit", "dt": 0.002, "theta": 0.5},
            {"t_end": 1.0, "ensemble": 16, "seed": 4},
        ),
        w,
        amplitude=0.03,
        cycles=8,
        transient=1,
        steps_per_cycle=100,
    )
    for a, b in zip(gk.rows(), osc.rows(), strict=True):
        for key in ("G_storage", "G_loss"):
            se = math.hypot(a[f"{key}_sem"], b[f"{key}_sem"])
            assert 0 < se < 0.05, (key, a, b)  # upper bound on the error bar
            assert abs(a[key] - b[key]) < 3 * se, (
                f"{key} at omega = {a['omega']}: green-kubo {a[key]:.4g} +- "
                f"{a[key + '_sem']:.2g}, oscillatory {b[key]:.4g} +- {b[key + '_sem']:.2g}: more "
                "than 3 combined standard errors apart"
            )


def test_metropolis_scene_runs_implicit_with_a_warning_and_no_integrator_is_fine():
    tab = oscillatory_moduli(
        lattice_scene(integrator={"type": "metropolis", "dt": 1e-3}),
        [1.0],
        amplitude=1e-4,
        cycles=1,
        transient=1,
        steps_per_cycle=64,
    )
    assert any("implicit theta = 1/2" in w for w in tab.info["warnings"])
    sc = lattice_scene()
    bare = Scene.model_validate({"model": sc.model.model_dump()})
    a = oscillatory_moduli(bare, [3.0], amplitude=1e-4, cycles=1, transient=1)
    ex = linear_spectrum(sc.compile(), [3.0])[0]
    assert abs(a.G_storage[0] / ex.real - 1) < 2e-3


def test_rheology_cli_writes_the_contract_files(tmp_path):
    p = tmp_path / "lat.yaml"
    p.write_text(lattice_scene().to_yaml())
    out = tmp_path / "out"
    code = femld_cli(
        [
            "rheology",
            str(p),
            "--omega",
            "0.1:10:3",
            "--amplitude",
            "1e-4",
            "--cycles",
            "1",
            "--transient",
            "1",
            "--steps-per-cycle",
            "64",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    head = (out / "moduli.csv").read_text().splitlines()[0].split(",")
    assert tuple(head) == COLUMNS
    js = json.loads((out / "moduli.json").read_text())
    assert js["columns"] == list(COLUMNS) and len(js["rows"]) == 3
    assert "exact_zero_temperature" in js
    assert (out / "moduli.png").stat().st_size > 1000


def test_rheology_bad_input(tmp_path, capsys):
    p = tmp_path / "lat.yaml"
    p.write_text(lattice_scene().to_yaml())
    # beyond the Nyquist limit pi / dt of the scene's step
    assert femld_cli(["rheology", str(p), "--omega", "1e5", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Nyquist limit" in err and "Traceback" not in err
    assert femld_cli(["rheology", str(p), "--omega", "0:1:3", "--out", str(tmp_path / "o")]) == 2
    assert "--omega" in capsys.readouterr().err
    assert (
        femld_cli(["rheology", str(p), "--method", "green-kubo", "--out", str(tmp_path / "o")]) == 2
    )
    assert "thermal" in capsys.readouterr().err
    with pytest.raises(ModelError, match="implicit"):
        oscillatory_moduli(
            lattice_scene(integrator={"type": "metropolis", "dt": 1e-3}),
            [1.0],
            strict_integrator=False,
        )
    with pytest.raises(ModelError, match="amplitude"):
        oscillatory_moduli(lattice_scene(), [1.0], amplitude=-1.0)


def test_drag_free_dofs_follow_the_imposed_strain():
    """A periodic Mikado cell (EA = 1e6, drag-free axial DOFs): at omega = 100, theta = 1/2, the
    loss modulus (2 % of G') matches the exact spectrum to 1 %; a lag of the fast DOFs behind
    the strain used to make it five times too large."""
    from femld.networks import mikado
    from femld.networks.paper import paper_material

    spec = mikado(
        9,
        length=2.5,
        box=(2.0, 2.0),
        seed=1,
        element_size=0.3,
        material=paper_material("ATP-120nm"),
        periodic=True,
    )
    sc = Scene.model_validate({"model": spec.model_dump()})
    m = sc.compile()
    assert len(m.fast_axial) > 0
    w = [100.0]
    ex = linear_spectrum(m, w)[0]
    tab = oscillatory_moduli(sc, w, amplitude=1e-4, cycles=2, transient=2, steps_per_cycle=200)
    assert abs(tab.G_loss[0] / ex.imag - 1) < 0.01, (tab.G_loss[0], ex)
    assert abs(tab.G_storage[0] / ex.real - 1) < 0.005, (tab.G_storage[0], ex)


def test_plate_protocol_storage_modulus_tends_to_the_box_modulus():
    """model.shear scenes are driven through the plate: at low omega G' -> linear_modulus
    (tau = F / H^2 convention) within 1 %, and G'' grows linearly in omega."""
    from femld.networks.lattice import triangular_lattice
    from femld.networks.shear import linear_modulus
    from femld.scene import SimpleShear

    spec = triangular_lattice(1.0, 4, 4, material=MAT, shear=SimpleShear(gamma=0.0))
    sc = Scene.model_validate({"model": spec.model_dump()})
    tab = oscillatory_moduli(sc, [1e-3, 1e-2], amplitude=1e-4, cycles=1, transient=1)
    G0 = linear_modulus(spec)
    assert abs(tab.G_storage[0] / G0 - 1) < 0.01, (tab.G_storage, G0)
    assert abs(math.log(tab.G_loss[1] / tab.G_loss[0]) / math.log(10) - 1) < 0.02
