"""Strain sweeps under exact sampling: plain and zero-variance stress columns, the start field,
and the `femld network` then `femld shear` recipe end to end.

The test network is a small Mikado network (10 filaments of length 2.5 in a 3 x 3 box, seed 3,
elements of at most 0.5: 38 elements) with the paper's ATP-120nm material at ``kT = 0.1``, run
with the scene of :func:`femld.networks.paper.paper_scene` (``metropolis``, ``theta = 1``,
``t* = 1`` in 80 steps, 8 members).  Over 24 seeds at ``gamma = 0.1`` the plain and
zero-variance means differed by ``z = (tau - tau_zv) / sqrt(sem^2 + sem_zv^2)`` with rms 0.99
and the ratio ``tau_sem / tau_zv_sem`` was at least 17 (median about 45; about 100 at
``gamma <= 0.03``).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from femld.cli import main
from femld.estimators import AthermalExpansion
from femld.networks import mikado
from femld.networks.paper import paper_scene
from femld.networks.shear import ShearTable, _model, athermal_response, strain_sweep
from femld.scene import Material, SimpleShear, ThermalBath

STRAINS = [1e-3, 0.01, 0.05]


def small_network(kT: float = 0.1):
    return mikado(
        10,
        length=2.5,
        box=(3.0, 3.0),
        seed=3,
        element_size=0.5,
        material=Material(EI=100.0, EA=1e6),
        bath=ThermalBath(kT=kT, xi=1.0, noise="consistent"),
        element_options={"frame": "corotational"},
        shear=SimpleShear(gamma=0.0),
    )


@pytest.fixture(scope="module")
def exact_table() -> ShearTable:
    scene = paper_scene(small_network(), tstar=1.0, steps=80, ensemble=8, seed=0)
    return strain_sweep(scene, STRAINS)


def test_sweep_reports_plain_and_zero_variance_columns(exact_table):
    table = exact_table
    for col in ("tau", "tau_sem", "tau_zv", "tau_zv_sem", "tau_zv_over_G0", "acceptance"):
        assert col in table.COLUMNS
    header = table.to_csv().splitlines()[0].split(",")
    assert {"tau", "tau_sem", "tau_zv", "tau_zv_sem", "acceptance"} <= set(header)
    rows = json.loads(table.to_json())["rows"]
    assert table.meta["estimator"] == "zero-variance" and table.meta["warnings"] == []
    for p, r in zip(table.points, rows, strict=True):
        assert r["tau_zv"] == pytest.approx(p.tau_zv) and r["tau_zv_sem"] == pytest.approx(
            p.tau_zv_sem
        )
        assert 0.0 < p.acceptance <= 1.0, f"gamma = {p.gamma}: acceptance {p.acceptance}"
        ratio = p.tau_sem / p.tau_zv_sem
        assert ratio >= 10.0, (
            f"gamma = {p.gamma:g}: the zero-variance SE {p.tau_zv_sem:.3g} should be at least "
            f"10x below the plain SE {p.tau_sem:.3g}; ratio {ratio:.3g}"
        )
        se = float(np.hypot(p.tau_sem, p.tau_zv_sem))
        z = (p.tau - p.tau_zv) / se
        assert abs(z) < 3.0, (
            f"gamma = {p.gamma:g}: plain tau = {p.tau:.5g} +/- {p.tau_sem:.2g} and zero-variance "
            f"tau_zv = {p.tau_zv:.5g} +/- {p.tau_zv_sem:.2g} (SE) should agree within 3 combined "
            f"SE ({se:.3g}); got {z:.2f}"
        )


def test_start_field_is_what_the_runs_started_from(exact_table):
    """Default: every member drawn from the equilibrium at its strain (the run summaries say
    ``equilibrium``), whatever ``model.shear.start`` says about Model.initial_q."""
    assert exact_table.meta["start"] == "equilibrium"
    assert json.loads(exact_table.to_json())["start"] == "equilibrium"
    assert all(p.start == "equilibrium" for p in exact_table.points)
    scene = paper_scene(small_network(), tstar=0.2, steps=8, ensemble=2)
    table = strain_sweep(scene, [1e-3], athermal=False, start="affine")
    assert table.meta["start"] == "reference", table.meta["start"]  # Model.initial_q: affine
    ref = scene.model_copy(update={"run": scene.run.model_copy(update={"start": "reference"})})
    assert strain_sweep(ref, [1e-3], athermal=False).meta["start"] == "reference"


def test_biased_integrator_leaves_the_zero_variance_column_out():
    scene = paper_scene(small_network(), tstar=0.2, steps=8, ensemble=2, integrator="implicit")
    assert [o.key for o in scene.observe] == ["shear_force", "shear_stress"]
    table = strain_sweep(scene, [1e-3], athermal=False)
    p = table.points[0]
    assert np.isfinite(p.tau) and np.isnan(p.tau_zv) and np.isnan(p.tau_zv_sem)
    assert table.meta["estimator"] == "plain"
    (w,) = table.meta["warnings"]
    assert "no tau_zv column" in w and "'implicit'" in w and "\n" not in w


def test_expansion_about_the_sweep_equilibrium_matches_the_estimator_s_own():
    """Where the estimator's own Newton solve finds the same equilibrium, expanding about the
    sweep's continuation solution gives the same tangent and control vector."""
    spec = small_network()
    ((_, _, _, q),) = athermal_response(spec.model_copy(update={"bath": None}), [0.01])
    model = _model(spec, 0.01)
    own = AthermalExpansion(model, "shear_force:zv")
    given = AthermalExpansion(model, "shear_force:zv", q0=q)
    assert np.allclose(given.q0, own.q0, rtol=0, atol=1e-8)
    g = np.random.default_rng(0).standard_normal(model.n_red)
    assert np.allclose(given.solve(g), own.solve(g), rtol=1e-6, atol=0)
    x = model.full(q[None] + 1e-3 * g[None])
    assert np.allclose(given.residual(given.reduced(x)), own.residual(own.reduced(x)))


def test_network_command_then_shear_runs_as_written(tmp_path):
    """The README recipe on a small network with a quick run: `femld network mikado ... -o
    net.yaml`, `femld validate net.yaml`, `femld shear net.yaml --strains ... --out DIR`."""
    net = tmp_path / "net.yaml"

    def femld(*argv):
        return subprocess.run(
            [sys.executable, "-m", "femld.cli", *argv],
            capture_output=True,
            text=True,
            timeout=300,
        )

    cmd = ["network", "mikado", "--filaments", "10", "--seed", "3", "--kT", "1"]
    quick = ["--element-size", "0.5", "--tstar", "0.5", "--steps", "40", "--ensemble", "4"]
    r = femld(*cmd, *quick, "-o", str(net))
    assert r.returncode == 0 and "Warning" not in r.stderr, r.stderr
    text = net.read_text()
    assert text.startswith("# Generated by `femld network`") and "paper_scene" in text
    r = femld("validate", str(net))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    out = tmp_path / "out" / "shear"
    r = femld("shear", str(net), "--strains", "1e-3:0.1:3", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stderr, r.stderr
    data = json.loads((out / "shear.json").read_text())
    assert data["start"] == "equilibrium" and data["meta"]["estimator"] == "zero-variance"
    assert [p["start"] for p in data["points"]] == ["equilibrium"] * 3
    header = (out / "shear.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["gamma", "tau", "tau_sem", "afn"]
    assert {"tau_zv", "tau_zv_sem", "acceptance"} <= set(header)
    assert all(np.isfinite(r["tau_zv"]) and r["tau_zv_sem"] > 0 for r in data["rows"])


def test_shear_cli_prints_the_zero_variance_warning(tmp_path, capsys):
    from femld.scene import Scene

    scene = paper_scene(small_network(), tstar=0.2, steps=8, ensemble=2, integrator="implicit")
    path = tmp_path / "net.yaml"
    path.write_text(scene.to_yaml())
    rc = main(["shear", str(path), "--strains", "1e-3", "--no-athermal", "--out", str(tmp_path)])
    assert rc == 0
    err = capsys.readouterr().err
    assert err.count("femld: warning: no tau_zv column") == 1, err
    data = json.loads((tmp_path / "shear.json").read_text())
    assert data["meta"]["warnings"] and np.isnan(data["rows"][0]["tau_zv"])
    assert Scene.from_yaml(path).integrator.type == "implicit"


def test_bad_network_run_option_is_named(tmp_path, capsys):
    rc = main(["network", "mikado", "--kT", "1", "--steps", "0", "-o", str(tmp_path / "n.yaml")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--steps 0" in err and "positive" in err and "Traceback" not in err


def test_an_interrupted_cli_sweep_keeps_its_levels_and_resumes_to_the_same_numbers(
    tmp_path, monkeypatch, capsys
):
    """SIGINT in the second thermal level: exit 130, shear.json holds the first level marked
    ``"complete": false``; ``--resume`` runs the others, and the table equals the
    uninterrupted sweep's bitwise (each level has its own seed; the athermal continuation is
    recomputed)."""
    import femld.networks.shear as shear_mod
    from femld.cli import main
    from femld.scene import Scene

    scene = paper_scene(small_network(), tstar=0.2, steps=8, ensemble=2, seed=1)
    path = tmp_path / "net.yaml"
    path.write_text(scene.to_yaml())
    args = ["shear", str(path), "--strains", "1e-3,0.01,0.05", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0

    real, calls = shear_mod._thermal_level, []

    def interrupted(scene, model, i, *rest, **kw):
        calls.append(i)
        if i == 1:
            raise KeyboardInterrupt
        return real(scene, model, i, *rest, **kw)

    monkeypatch.setattr(shear_mod, "_thermal_level", interrupted)
    out = tmp_path / "cut"
    assert main([*args, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "1 of 3 thermal levels are kept" in err and "--resume" in err
    part = json.loads((out / "shear.json").read_text())
    assert part["meta"]["complete"] is False and part["meta"]["thermal_done"] == [0]
    assert np.isfinite(part["points"][0]["tau"]) and np.isnan(part["points"][1]["tau"])

    monkeypatch.setattr(shear_mod, "_thermal_level", real)
    calls.clear()
    assert main([*args, "--out", str(out), "--resume"]) == 0
    whole = json.loads((tmp_path / "whole" / "shear.json").read_text())
    again = json.loads((out / "shear.json").read_text())
    assert again["meta"]["complete"] is True and again["meta"]["thermal_done"] == [0, 1, 2]
    skip = {"wall_s"}
    for a, b in zip(whole["points"], again["points"], strict=True):
        assert {k: v for k, v in a.items() if k not in skip} == {
            k: v for k, v in b.items() if k not in skip
        }
    d = scene.to_dict()
    d["run"]["seed"] = 2  # another scene: its partial table is not this one's
    (tmp_path / "other.yaml").write_text(Scene.model_validate(d).to_yaml())
    monkeypatch.setattr(shear_mod, "_thermal_level", interrupted)
    assert main([*args, "--out", str(tmp_path / "cut2")]) == 130
    monkeypatch.setattr(shear_mod, "_thermal_level", real)
    other = ["shear", str(tmp_path / "other.yaml"), "--strains", "1e-3,0.01,0.05", "--quiet"]
    assert main([*other, "--out", str(tmp_path / "cut2"), "--resume"]) == 2
    assert "partial sweep of another scene" in capsys.readouterr().err
