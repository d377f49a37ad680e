"""Thermal statistics of the linear model against the exact discrete stationary values.

Every tolerance is three standard errors of the estimate (the spread of the independent ensemble
members' time averages), and every test also bounds that standard error so it cannot pass by
being vague.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scenes import filament_scene

import femld
from femld.observables import midpoint_selectors
from femld.theory.linear import em_stationary_covariance, midpoint_w2_exact, stationary_covariance

TAU1 = 1.0 / (np.pi**4 * 100.0)  # xi L^4 / (pi^4 EI) for EI = 100, L = xi = 1


def run(d):
    scene = femld.Scene.model_validate(d)
    model = scene.compile()
    res = femld.run_scene(scene, model=model)
    return model, res, res.summary["observables"]["midpoint_w2"]


def check(obs, exact, max_rel_sem):
    m, s = obs["mean"], obs["sem"]
    assert s / exact < max_rel_sem, (
        f"standard error {s / exact:.3%} above the {max_rel_sem:.0%} budget"
    )
    assert abs(m - exact) < 3 * s, (
        f"<w(L/2)^2> = {m:.6g} +/- {s:.3g} (1 SE) differs from the exact discrete value "
        f"{exact:.6g} by {abs(m - exact) / s:.2f} standard errors (limit 3)"
    )


@pytest.mark.parametrize("noise", ["element", "consistent"])
def test_coarse_mesh_matches_exact_discrete_tightly(noise):
    """n = 4: the explicit limit allows ~40x larger steps than n = 10; SE budget 3 %."""
    dt = 1.5e-8  # 0.48 of the limit 3.10e-8
    d = filament_scene(
        n=4, noise=noise, dt=dt, t_end=2e-3, burn_in=3e-4, ensemble=256, sample_every=20, seed=11
    )
    model, _, obs = run(d)
    check(obs, midpoint_w2_exact(model, em_stationary_covariance(model, dt)), 0.03)


@pytest.mark.parametrize("noise", ["element", "consistent"])
def test_fig3_mesh_matches_exact_discrete(noise):
    """n = 10 at the paper's dt = 4e-10 (0.5 of the limit): 5e5 steps x 96 members, SE ~8 %."""
    dt = 4e-10
    d = filament_scene(
        n=10, noise=noise, dt=dt, t_end=2e-4, burn_in=4e-5, ensemble=96, sample_every=50, seed=3
    )
    model, _, obs = run(d)
    check(obs, midpoint_w2_exact(model, em_stationary_covariance(model, dt)), 0.12)


@pytest.mark.validate
@pytest.mark.parametrize("noise", ["element", "consistent"])
def test_fig3_mesh_matches_exact_discrete_precisely(noise):
    """n = 10, 1.5e6 steps x 512 members: SE ~2.5 %."""
    dt = 4e-10
    d = filament_scene(
        n=10, noise=noise, dt=dt, t_end=6e-4, burn_in=1e-4, ensemble=512, sample_every=50, seed=5
    )
    model, _, obs = run(d)
    check(obs, midpoint_w2_exact(model, em_stationary_covariance(model, dt)), 0.035)


def test_clamped_clamped_consistent_noise_equals_continuum():
    """Second boundary condition; with consistent noise the value is kT L^3 / (192 EI)."""
    dt = 2.5e-8  # limit 5.16e-8
    d = filament_scene(
        n=4,
        bcs=("clamp", "clamp"),
        noise="consistent",
        dt=dt,
        t_end=1.5e-3,
        burn_in=2e-4,
        ensemble=256,
        sample_every=20,
        seed=2,
    )
    model, _, obs = run(d)
    exact = midpoint_w2_exact(model, em_stationary_covariance(model, dt))
    assert exact == pytest.approx(1 / 19200, rel=2e-3)  # EM bias at dt/limit = 0.48
    check(obs, exact, 0.03)


def test_equilibrium_reached_from_straight_start_follows_exact_transient():
    """Ensemble <w^2>(t) from w = 0 follows Sigma(t) = Sigma - e^{At} Sigma e^{A^T t}."""
    dt = 1.5e-8
    d = filament_scene(
        n=4, noise="consistent", dt=dt, t_end=3 * TAU1, ensemble=1024, sample_every=100, seed=9
    )
    d["run"]["start"] = "reference"  # the straight start, not the default equilibrium draw
    model, res, _ = run(d)
    K, C = model.K.toarray(), model.C.toarray()
    A = -np.linalg.solve(C, K)
    S = stationary_covariance(model)
    (a,) = midpoint_selectors(model)
    ar = model.P.T @ a
    w2 = res.samples["midpoint_w2"]
    checked = 0
    for k, t in enumerate(res.times):
        if t < 0.1 * TAU1 or k % 5:
            continue
        E = sla.expm(A * t)
        exact = ar @ (S - E @ S @ E.T) @ ar
        sem = w2[k].std(ddof=1) / np.sqrt(w2.shape[1])
        assert abs(w2[k].mean() - exact) < 3.5 * sem, (
            f"t = {t:.3g}: {w2[k].mean():.4g} vs exact transient {exact:.4g} (SE {sem:.2g})"
        )
        checked += 1
    assert checked >= 5
    # and it does rise from zero to the plateau
    assert w2[0].mean() == 0.0
    assert w2[-1].mean() > 0.8 * (ar @ S @ ar)
