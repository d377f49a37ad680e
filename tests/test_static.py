"""Static zero-temperature solutions against Euler-Bernoulli closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import filament_scene

import femld
from femld.observables import midpoint_selectors
from femld.static import solve_static


def solve(d):
    model = femld.Scene.model_validate(d).compile()
    res = solve_static(model)
    return model, model.full(res.q[None])[0]


@pytest.mark.parametrize("n", [1, 3, 10])
@pytest.mark.parametrize("angle", [0.0, 0.7])
def test_cantilever_tip_load(n, angle):
    L, EI, P = 2.0, 3.0, 0.25
    t = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-t[1], t[0]])
    d = filament_scene(
        n=n,
        EI=EI,
        bcs=("clamp", None),
        bath=False,
        points=((0.0, 0.0), tuple(L * t)),
        loads=[{"type": "point", "filament": "f1", "at": "end", "force": list(P * nrm)}],
    )
    model, x = solve(d)
    tip = model.filaments[0].nodes[-1] * 3
    w = x[tip : tip + 2] @ nrm
    assert w == pytest.approx(P * L**3 / (3 * EI), rel=1e-10)
    assert x[tip + 2] == pytest.approx(P * L**2 / (2 * EI), rel=1e-10)


@pytest.mark.parametrize("n", [2, 4, 10])
def test_hinged_uniform_load(n):
    L, EI, q = 1.0, 100.0, -1.0
    d = filament_scene(
        n=n,
        EI=EI,
        bath=False,
        loads=[{"type": "distributed", "filament": "f1", "q": [0.0, q]}],
    )
    model, x = solve(d)
    (a,) = midpoint_selectors(model)
    assert a @ x == pytest.approx(5 * q * L**4 / (384 * EI), rel=1e-10)
    # every node on the exact curve w(x) = q x (L^3 - 2 L x^2 + x^3) / (24 EI)
    X = model.X[:, 0]
    w_exact = q * X * (L**3 - 2 * L * X**2 + X**3) / (24 * EI)
    assert np.allclose(x[1::3], w_exact, rtol=1e-10, atol=1e-14)
    # end slope q L^3 / (24 EI)
    assert x[2] == pytest.approx(q * L**3 / (24 * EI), rel=1e-10)


def test_clamped_clamped_point_load_at_midspan():
    L, EI, P = 1.0, 10.0, -2.0
    d = filament_scene(
        n=4,
        EI=EI,
        bcs=("clamp", "clamp"),
        bath=False,
        loads=[{"type": "point", "filament": "f1", "at": 2, "force": [0.0, P]}],
    )
    model, x = solve(d)
    assert x[2 * 3 + 1] == pytest.approx(P * L**3 / (192 * EI), rel=1e-10)


def test_prescribed_transverse_displacement_linear():
    d = filament_scene(n=4, bcs=("clamp", None), bath=False)
    d["model"]["supports"].append(
        {"type": "prescribed", "filament": "f1", "at": "end", "displacement": [0.0, 0.01]}
    )
    model, x = solve(d)
    # clamped-pinned with prescribed tip deflection: w = d (3 L x^2 - x^3)/(2 L^3)... at the tip
    assert x[4 * 3 + 1] == pytest.approx(0.01, rel=1e-12)
    X = model.X[:, 0]
    assert np.allclose(x[1::3], 0.01 * (3 * X**2 - X**3) / 2, rtol=1e-10, atol=1e-15)


def test_newton_on_extensible_model_small_load_matches_linear():
    load = [{"type": "distributed", "filament": "f1", "q": [0.0, -1e-3]}]
    lin = filament_scene(n=6, bath=False, loads=load)
    nl = filament_scene(n=6, bath=False, loads=load, EA=1e6)
    _, xl = solve(lin)
    model, xn = solve(nl)
    assert np.allclose(xn[1::3], xl[1::3], rtol=1e-4, atol=1e-12)


def test_newton_stops_at_the_rounding_floor_of_a_prestressed_stiff_filament():
    """A filament closed through a periodic cell and stretched to tension 20 at EA = 1e10
    (fixed frame): the residual cannot fall below the rounding of its element forces, which
    exceeds 1e-10 of the (tiny) load scale; Newton stops there instead of failing."""
    import math

    from femld.scene import Scene

    a = 1 / math.sqrt(2)
    R = 1.0 + 20.0 / 1e10
    gamma = math.sqrt((R / a) ** 2 - 1) - 1
    sc = Scene.model_validate(
        {
            "model": {
                "dimension": 2,
                "filaments": [
                    {
                        "id": "f",
                        "points": [[0.0, 0.0], [a, a]],
                        "n_elements": 128,
                        "material": {"EI": 1.0, "EA": 1e10},
                    }
                ],
                "crosslinks": [{"type": "rigid", "nodes": [["f", "start"], ["f", "end"]]}],
                "periodic": {"box": [a, a], "gamma": gamma},
            }
        }
    )
    m = sc.compile()
    res = solve_static(m)
    fe = m.elements.internal_force(m.element_dofs(m.full(res.q[None])))
    assert res.residual < 1e-9 * np.abs(fe).max(), (res.residual, np.abs(fe).max())


def test_solve_reports_stability_and_returns_the_stable_buckled_branch(tmp_path, capsys):
    """``femld solve`` on the README's first run (hinged, n = 4, end pushed in by 3 eps_c0):
    Newton from the straight state ends on the straight saddle (F = 3 F_c0); the solve leaves
    it for the buckled minimum, whose uniform axial force is exactly the discrete model's
    Euler load (von Karman strain, hinged Hermite beam: the lowest eigenvalue of (K_b, G)),
    and says so.  ``--branch as-is`` keeps the saddle with a warning."""
    import json
    from pathlib import Path

    import scipy.linalg as sl

    from femld.cli import main as femld_cli
    from femld.theory.buckling import hinged_beam_matrices

    scene = Path(__file__).resolve().parents[1] / "examples" / "first_run.yaml"
    Kb, G = hinged_beam_matrices(4, 1.0, 100.0)
    F_c = float(sl.eigh(Kb, G, eigvals_only=True)[0])
    assert femld_cli(["solve", str(scene), "--out", str(tmp_path / "s"), "--quiet"]) == 0
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    F = s["observables"]["axial_force"]["mean"]
    assert s["stable"] is True and s["lowest_eigenvalue"] > 0
    assert s["branch"].startswith("stable minimum") and s["unstable_lowest_eigenvalue"] < 0
    assert abs(F - F_c) < 1e-6 * F_c, f"F = {F!r}, discrete Euler load {F_c!r}"
    capsys.readouterr()
    assert femld_cli(["solve", str(scene), "--out", str(tmp_path / "a"), "--branch", "as-is"]) == 0
    out = capsys.readouterr()
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert a["stable"] is False and a["lowest_eigenvalue"] < 0
    assert abs(a["observables"]["axial_force"]["mean"] / (np.pi**2 * 100.0) - 3.0) < 1e-3
    assert "the equilibrium is unstable" in out.err and "UNSTABLE" in out.out
    assert "the equilibrium is unstable" in a["warnings"][0]


def test_solve_of_a_stable_linear_model_says_stable():
    sc = femld.Scene.model_validate(filament_scene(n=6))
    q, s = femld.solve_scene(sc)
    assert s["stable"] is True and s["lowest_eigenvalue"] > 0 and s["branch"].startswith("as")
