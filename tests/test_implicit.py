"""implicit theta-method: exact stationary covariance, theta = 1 bias, stability at any dt."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scenes import filament_scene

import femld
from femld.api import build_integrator
from femld.integrators.base import State
from femld.static import solve_static
from femld.theory.linear import chain_stationary_covariance, midpoint_w2_exact

TAU1 = 1.0 / (np.pi**4 * 100.0)
EI, EA, L = 100.0, 1e6, 1.0
EPS_C = np.pi**2 * EI / (EA * L**2)


def implicit_scene(dt, theta=0.5, stationary="plain", noise="consistent", **kw):
    d = filament_scene(dt=dt, integrator="implicit", noise=noise, **kw)
    d["integrator"].update(theta=theta, stationary=stationary)
    return femld.Scene.model_validate(d)


def integrator_of(scene):
    model = scene.compile()
    return model, build_integrator(model, scene.integrator)


@pytest.mark.parametrize("dt_tau", [1e-6, 1e-2, 1.0, 10.0, 100.0])
def test_trapezoidal_keeps_stationary_covariance_exact_at_any_dt(dt_tau):
    model, integ = integrator_of(implicit_scene(dt_tau * TAU1, n=10))
    Sigma = chain_stationary_covariance(integ)  # discrete Lyapunov of the actual chain
    Kinv = np.linalg.inv(model.K.toarray())  # kT K^-1 with kT = 1
    assert np.allclose(Sigma, Kinv, rtol=1e-6, atol=1e-8 * np.abs(Kinv).max())


@pytest.mark.parametrize("dt_tau", [0.01, 1.0, 10.0])
def test_backward_euler_mode_variance_shrinks_by_one_plus_lambda_dt_half(dt_tau):
    dt = dt_tau * TAU1
    model, integ = integrator_of(implicit_scene(dt, theta=1.0, n=6))
    K, C = model.K.toarray(), model.C.toarray()
    lam, V = sla.eigh(K, C)  # V^T C V = I
    expected = V @ np.diag(1.0 / (lam * (1 + lam * dt / 2))) @ V.T
    assert np.allclose(chain_stationary_covariance(integ), expected, rtol=1e-8, atol=1e-14)
    if dt_tau >= 1.0:
        assert midpoint_w2_exact(model, chain_stationary_covariance(integ)) * 4800 < 0.7


@pytest.mark.parametrize("theta", [0.75, 1.0])
@pytest.mark.parametrize("dt_tau", [0.1, 10.0])
def test_exact_stationary_noise_option_for_any_theta(theta, dt_tau):
    model, integ = integrator_of(implicit_scene(dt_tau * TAU1, theta=theta, stationary="exact"))
    Kinv = np.linalg.inv(model.K.toarray())
    assert np.allclose(chain_stationary_covariance(integ), Kinv, rtol=1e-8, atol=1e-14)


def test_trapezoidal_large_step_simulation_hits_fig3_value():
    """dt = tau_1 (1.3e5 x the explicit limit): <w(L/2)^2> within 3 SE of kT L^3/48EI."""
    sc = implicit_scene(
        TAU1, n=10, t_end=300 * TAU1, burn_in=10 * TAU1, ensemble=128, sample_every=1, seed=4
    )
    res = femld.run_scene(sc)
    o = res.summary["observables"]["midpoint_w2"]
    exact = 1 / 4800
    assert o["sem"] / exact < 0.03, "SE budget 3 %"
    assert abs(o["mean"] - exact) < 3 * o["sem"], (
        f"{o['mean']:.5g} +/- {o['sem']:.3g} vs {exact:.5g}: "
        f"{abs(o['mean'] - exact) / o['sem']:.2f} SE (limit 3)"
    )


def test_linear_factorisation_is_reused():
    model, integ = integrator_of(implicit_scene(1e-4, n=10))
    assert integ.dense and integ._MT.shape == (model.n_red, model.n_red)
    model, integ = integrator_of(implicit_scene(1e-4, n=300))
    assert not integ.dense and hasattr(integ, "_lu")
    st = integ.advance(State.initial(model, 2, 0), 5)
    assert np.all(np.isfinite(st.q))


def test_theta_out_of_range_rejected():
    with pytest.raises(femld.ModelError, match="0.5 <= theta <= 1"):
        integrator_of(implicit_scene(1e-4, theta=0.3))


def compressed(ratio, dim=2, **kw):
    pts = ((0, 0), (1, 0)) if dim == 2 else ((0, 0, 0), (1, 0, 0))
    d = filament_scene(EA=EA, points=pts, integrator="implicit", **kw)
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [-ratio * EPS_C * L] + [0.0] * (dim - 1),
    }
    return femld.Scene.model_validate(d)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("theta", [0.5, 1.0])
def test_nonlinear_relaxation_at_large_dt_reaches_buckled_static_state(dim, theta):
    """dt = 0.1 tau_1 (3000 x the explicit limit).  theta = 1 converges fast; theta = 1/2
    damps the stiffest modes only weakly (amplification -> -1), hence the looser tolerance.
    (At dt > 2 / |lambda_unstable| backward Euler would even stabilise the straight state.)"""
    load = [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0] + [0.0] * (dim - 2)}]
    sc = compressed(3.0, dim=dim, n=6, bath=False, loads=load, dt=0.1 * TAU1, t_end=1.0)
    d = sc.to_dict()
    d["integrator"]["theta"] = theta
    sc = femld.Scene.model_validate(d)
    model, integ = integrator_of(sc)
    st = State.initial(model, 1, 0)
    st = integ.advance(st, 600)
    assert np.all(np.isfinite(st.q))
    static = solve_static(model, q0=st.q[0])
    tol = 1e-6 if theta == 1.0 else 1e-4
    assert np.allclose(st.q[0], static.q, rtol=tol, atol=tol * np.abs(static.q).max())


@pytest.mark.parametrize("dt_tau", [1e-12, 1e-3, 1.0, 10.0])
def test_nonlinear_thermal_run_stays_finite_and_axially_equilibrated(dt_tau):
    sc = compressed(
        3.0, n=6, dt=dt_tau * TAU1, t_end=40 * dt_tau * TAU1, ensemble=8, noise="consistent"
    )
    model, integ = integrator_of(sc)
    st = integ.advance(State.initial(model, 8, 1), 40)
    assert np.all(np.isfinite(st.q))
    from femld.assembly import ForceEvaluator

    r = ForceEvaluator(model).residual(st.q)[:, model.fast_axial]
    assert np.abs(r).max() < 1e-6 * EA * EPS_C, "axial equilibrium must hold after each step"
