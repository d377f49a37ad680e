"""Numerically hard cases that must stay stable (marker ``hard``; part of the default CI run).

Each case runs a fixed number of steps and asserts finite states, bounded energy and, where
one is known, the right equilibrium.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import filament_scene

import femld
from femld.api import build_integrator
from femld.assembly import ForceEvaluator, total_energy
from femld.integrators.base import StabilityError, State
from femld.theory.buckling import discrete_axial_force, hinged_beam_matrices
from femld.theory.linear import chain_stationary_covariance, midpoint_w2_exact

pytestmark = pytest.mark.hard

L = 1.0


def tau1(EI):
    return L**4 / (np.pi**4 * EI)


def compressed_scene(ratio, EI=100.0, EA=1e6, n=6, dim=2, **kw):
    pts = ((0, 0), (1, 0)) if dim == 2 else ((0, 0, 0), (1, 0, 0))
    d = filament_scene(EI=EI, EA=EA, points=pts, **kw)
    eps_c = np.pi**2 * EI / (EA * L**2)
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [-ratio * eps_c * L] + [0.0] * (dim - 1),
    }
    return d


def run_steps(d, n_steps, B=8, seed=0):
    sc = femld.Scene.model_validate(d)
    model = sc.compile()
    integ = build_integrator(model, sc.integrator)
    st_ = integ.advance(State.initial(model, B, seed), n_steps)
    assert np.all(np.isfinite(st_.q)), "state went non-finite"
    return model, integ, st_


def bounded_energy(model, q, kT=1.0, factor=50.0, offset=0.0):
    """Elastic energy per member below ``factor`` x equipartition (+ a static offset)."""
    E = total_energy(model, q)
    assert np.all(E < offset + factor * 0.5 * kT * model.n_red), (
        f"energy {E.max():.3g} above {factor} x equipartition ({0.5 * kT * model.n_red:.3g})"
    )


@pytest.mark.parametrize("xi_axial", [0.0, 1e-6])
def test_very_stiff_axial(xi_axial):
    """EA L/kT = 1e9 in the fast-axial limit and with almost no axial drag (implicit)."""
    EA = 1e9
    d = compressed_scene(
        0.0,
        EA=EA,
        n=4,
        noise="consistent",
        xi_axial=xi_axial,
        integrator="implicit",
        dt=0.01 * tau1(100.0),
        t_end=1.0,
    )
    model, _, st_ = run_steps(d, 400, B=16)
    bounded_energy(model, st_.q)
    r = ForceEvaluator(model).residual(st_.q)
    if xi_axial == 0.0:
        assert np.abs(r[:, model.fast_axial]).max() < 1e-6, "axial equilibrium"
    # the instantaneous axial force fluctuates with the stretching mode, whose equipartition
    # gives sd(F) ~ sqrt(EA kT / L) (3e4 here): ten of those bound every member
    from femld.observables import compile_observables, evaluate

    obs = compile_observables(model, [femld.ObservableSpec(name="axial_force")])
    F = evaluate(model, obs, model.full(st_.q))["axial_force"]
    assert np.all(np.abs(F) < 10 * np.sqrt(EA * 1.0 / L)), f"|F| up to {np.abs(F).max():.3g}"


def test_very_fine_mesh_linear_implicit():
    """n = 200 at dt = 0.01 tau_1: exact stationary covariance and a bounded run."""
    d = filament_scene(
        n=200, noise="consistent", integrator="implicit", dt=0.01 * tau1(100.0), t_end=1.0
    )
    model, integ, st_ = run_steps(d, 300, B=4)
    bounded_energy(model, st_.q)
    Sigma = chain_stationary_covariance(integ)
    # exact in theory; 1e-3 is the conditioning of the discrete Lyapunov solve (|mu| -> 1)
    assert midpoint_w2_exact(model, Sigma) == pytest.approx(1 / 4800, rel=1e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_deep_post_buckling(dim):
    """eps / eps_c0 = 50: buckled far beyond the Euler strain; force tends to F_c0."""
    EI = 100.0
    d = compressed_scene(
        50.0,
        n=6,
        dim=dim,
        noise="consistent",
        integrator="implicit",
        dt=0.002 * tau1(EI),
        t_end=3000 * 0.002 * tau1(EI),
        burn_in=1000 * 0.002 * tau1(EI),
        ensemble=8,
        sample_every=10,
        observe=("axial_force", "energy"),
    )
    d["integrator"]["theta"] = 1.0
    res = femld.run_scene(femld.Scene.model_validate(d))
    assert np.all(np.isfinite(res.state.q))
    o = res.summary["observables"]["axial_force"]
    F, s = o["mean"] / (np.pi**2 * EI), o["sem"] / (np.pi**2 * EI)
    # the instantaneous force fluctuates by ~sqrt(EA kT / L) ~ F_c0; its mean tends to F_c0
    assert 0.8 < F < 1.25 and s < 0.1, f"<F>/F_c0 = {F:.3f} +/- {s:.3f}"
    Kb, G = hinged_beam_matrices(6, L, EI)
    eps = 50 * np.pi**2 * EI / 1e6
    assert discrete_axial_force(eps, Kb, G, 1e6, L, 1.0, dim=dim) / (np.pi**2 * EI) == (
        pytest.approx(1.0, abs=0.05)
    )


@pytest.mark.parametrize("EA", [None, 1e4])
def test_soft_filament(EA):
    """EI / (kT L) = 1: thermal deflections of order L/7; implicit stays bounded."""
    EI = 1.0
    d = filament_scene(
        n=10, EI=EI, EA=EA, noise="consistent", integrator="implicit", dt=0.05 * tau1(EI), t_end=1.0
    )
    model, integ, st_ = run_steps(d, 400, B=32)
    bounded_energy(model, st_.q)
    w = np.sqrt(np.mean(model.full(st_.q)[:, 5 * 3 + 1] ** 2))
    assert 0.02 < w < 0.5, f"rms midpoint deflection {w:.3g}"
    if EA is None:
        assert midpoint_w2_exact(model, chain_stationary_covariance(integ)) == pytest.approx(
            1 / 48, rel=1e-9
        )


@pytest.mark.parametrize("dt_tau", [1e-12, 10.0])
@pytest.mark.parametrize("EA", [None, 1e6])
def test_tiny_and_huge_dt_for_implicit(dt_tau, EA):
    d = filament_scene(
        n=10, EA=EA, noise="consistent", integrator="implicit", dt=dt_tau * tau1(100.0), t_end=1.0
    )
    model, integ, st_ = run_steps(d, 50, B=4)
    bounded_energy(model, st_.q)
    if EA is None:
        # exact in theory; at dt = 1e-12 tau_1 the chain matrix is I - O(1e-12) and the
        # discrete Lyapunov solve loses about 7 digits
        Sigma = chain_stationary_covariance(integ)
        assert midpoint_w2_exact(model, Sigma) == pytest.approx(1 / 4800, rel=1e-4)


@pytest.mark.parametrize("kind", ["euler-maruyama", "finite-axial-drag"])
def test_explicit_limit_refused_above_bounded_below(kind):
    if kind == "euler-maruyama":
        d = filament_scene(n=10, dt=1e-9)
    else:
        d = compressed_scene(0.0, n=4, xi_axial=0.5, dt=1e-9)
        d["integrator"]["type"] = kind
    sc = femld.Scene.model_validate(d)
    model = sc.compile()
    probe = build_integrator(model, sc.integrator.model_copy(update={"dt": 1e-30}))
    limit = probe.stability_limit()
    with pytest.raises(StabilityError, match=f"{limit:.6g}"):
        build_integrator(model, sc.integrator.model_copy(update={"dt": 1.01 * limit}))
    integ = build_integrator(model, sc.integrator.model_copy(update={"dt": 0.99 * limit}))
    st_ = integ.advance(State.initial(model, 4, 0), 3000)
    assert np.all(np.isfinite(st_.q))
    bounded_energy(model, st_.q, factor=200.0)


@settings(max_examples=25, deadline=None)
@given(
    EI=st.floats(1.0, 1e4),
    EA=st.one_of(st.none(), st.floats(1e2, 1e9)),
    n=st.integers(2, 24),
    dt_tau=st.floats(1e-9, 10.0),
    kT=st.floats(0.1, 10.0),
    bcs=st.sampled_from(
        [("hinge", "hinge"), ("clamp", "clamp"), ("clamp", None), ("clamp", "hinge")]
    ),
    theta=st.sampled_from([0.5, 0.75, 1.0]),
    noise=st.sampled_from(["element", "consistent"]),
)
def test_random_valid_scenes_never_go_non_finite_with_implicit(
    EI, EA, n, dt_tau, kT, bcs, theta, noise
):
    d = filament_scene(
        n=n,
        EI=EI,
        EA=EA,
        bcs=bcs,
        noise=noise,
        integrator="implicit",
        dt=dt_tau * tau1(EI),
        t_end=1.0,
    )
    d["model"]["bath"]["kT"] = kT
    d["integrator"]["theta"] = theta
    model, _, st_ = run_steps(d, 20, B=2)
    bounded_energy(model, st_.q, kT=kT, factor=1e3)


def test_non_finite_run_stops_and_keeps_its_record(tmp_path, monkeypatch):
    """The CLI writes the partial summary with the step, time and DOF of the failure."""
    import yaml

    from femld.cli import main
    from femld.integrators.implicit import Implicit

    orig = Implicit.advance

    def poisoned(self, state, n):
        new = orig(self, state, n)
        if new.step >= 30:
            new.q[1, 2] = np.inf
        return new

    monkeypatch.setattr(Implicit, "advance", poisoned)
    d = filament_scene(n=4, integrator="implicit", dt=1e-5, t_end=1e-3, ensemble=2, sample_every=10)
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(d))
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert "step 20" in s["error"] and "step 30" in s["error"] and "member 1" in s["error"]
    assert s["observables"]["midpoint_w2"]["n_samples"] == 3
