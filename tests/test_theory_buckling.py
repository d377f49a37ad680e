"""Tests of femld.theory.buckling: exact thermal axial force of a hinged-hinged filament."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, optimize

from femld.theory.buckling import (
    bending_only_excess_strain_moments,
    chi2_weights_continuum,
    chi2_weights_discrete,
    continuum_axial_force,
    continuum_tail_power_sums,
    discrete_axial_force,
    hinged_beam_matrices,
    mean_axial_force,
    mean_excess_strain,
    saddle_point_axial_force,
)

# reference parameters: EI/(kT L) = 100, EA L/kT = 1e6
KT, L, EI, EA = 1.0, 1.0, 100.0, 1e6
FC0 = np.pi**2 * EI / L**2
EPSC0 = np.pi**2 * EI / (EA * L**2)

RATIOS = [0.0, 1.0, 3.0, 4.0, 10.0]
REF = {
    2: [-0.57, 0.26, 1.25, 1.26, 1.06],
    3: [-1.02, -0.25, 0.78, 0.95, 1.00],
}


# --------------------------------------------------------------------------------------------
# reference values and numerical convergence
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_reference_values(dim):
    F = continuum_axial_force(np.array(RATIOS) * EPSC0, EI, EA, L, KT, dim=dim) / FC0
    np.testing.assert_allclose(F, REF[dim], atol=0.01, rtol=0)


@pytest.mark.parametrize("dim", [2, 3])
def test_quadrature_converged(dim):
    eps = np.array([-5.0, 0.0, 1.0, 3.0, 10.0, 100.0]) * EPSC0
    F1 = continuum_axial_force(eps, EI, EA, L, KT, dim=dim)
    F3 = continuum_axial_force(eps, EI, EA, L, KT, dim=dim, resolution=3.0)
    np.testing.assert_allclose(F1, F3, rtol=1e-9, atol=1e-9 * FC0)


@pytest.mark.parametrize("dim", [2, 3])
def test_mode_tail_is_exact(dim):
    """Few explicit modes + analytic tail == many explicit modes + tail."""
    eps = np.array([0.0, 2.0, 5.0]) * EPSC0
    F_few = continuum_axial_force(eps, EI, EA, L, KT, dim=dim, n_modes=50)
    F_many = continuum_axial_force(eps, EI, EA, L, KT, dim=dim, n_modes=5000)
    np.testing.assert_allclose(F_few, F_many, rtol=1e-9, atol=1e-9 * FC0)
    # the tail matters at the 1e-4 level (documented truncation error of 2000 modes)
    F_trunc = continuum_axial_force(eps, EI, EA, L, KT, dim=dim, tail=False)
    dF = np.abs(F_trunc - F_many) / FC0
    bound = (dim - 1) * EA * KT * L**3 / (2 * np.pi**4 * EI**2 * 2000)
    assert np.all(dF <= 1.05 * bound), (dF, bound)
    assert dF[0] > 0.5 * bound


def _quad_force(g, a, eps, dim):
    """<F> L/kT for ONE weight g per plane by direct 1D quadrature over S (independent check)."""
    if dim == 2:  # S = g y^2, y ~ N(0,1); shift the exponent so that nothing underflows
        y0 = np.sqrt(max(eps, 0.0) / g)

        def f(y, k):
            s = g * y * y
            return np.exp(-(y * y - y0 * y0) / 2 - a * (s - eps) ** 2) * (eps - s) ** k

        pts = [y0] if y0 > 0 else None
        Z = [
            integrate.quad(
                f, 0, 50 + 2 * y0, args=(k,), points=pts, epsabs=0, epsrel=1e-12, limit=400
            )[0]
            for k in (0, 1)
        ]
    else:  # S = g (y1^2 + y2^2): exponential distribution with mean 2g
        s0 = max(eps, 0.0)

        def f(s, k):
            return np.exp(-(s - s0) / (2 * g) - a * (s - eps) ** 2) * (eps - s) ** k

        pts = [s0] if s0 > 0 else None
        Z = [
            integrate.quad(
                f,
                0,
                s0 + 100 * g + 20 / np.sqrt(a),
                args=(k,),
                points=pts,
                epsabs=0,
                epsrel=1e-12,
                limit=400,
            )[0]
            for k in (0, 1)
        ]
    return 2.0 * a * Z[1] / Z[0]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("g, a", [(1e-3, 5e5), (1e-2, 1e2), (1e-4, 1e8)])
def test_single_weight_against_quadrature(dim, g, a):
    for eps in np.array([-5.0, 0.0, 1.0, 5.0, 30.0]) * g:
        F = mean_axial_force([g], 2 * a, 1.0, 1.0, eps, dim)
        Fq = _quad_force(g, a, eps, dim)
        assert F == pytest.approx(Fq, rel=1e-8, abs=1e-8 * 0.5 / g), (eps, F, Fq)


# --------------------------------------------------------------------------------------------
# independent Monte Carlo over the mode amplitudes
# --------------------------------------------------------------------------------------------
MC_EI, MC_EA = 10.0, 1e4  # EI/(kT L) = 10, EA L/kT = 1e4
MC_MODES = 12


def _mc_force(g, dim, EA_, eps, n, rng, tilt):
    """Self-normalised importance-sampling estimate of <F> and its standard error.

    y_i ~ N(0, 1/(1 - 2 t g_i)) (t = 0: the plain bending-only Gaussian), S = sum g_i y_i^2,
    weight exp(-a (S - eps)^2 - t S) (the t S term undoes the exponential tilt).
    """
    a = EA_ * L / (2 * KT)
    gg = np.tile(g, dim - 1)
    t = 0.0
    if tilt:  # tilt at the mean-field saddle, found here independently of the module
        t = optimize.brentq(
            lambda t: t / (2 * a) - eps + np.sum(gg / (1 - 2 * t * gg)),
            -1e8,
            (1 - 1e-12) / (2 * gg.max()),
        )
    y = rng.standard_normal((n, gg.size)) / np.sqrt(1 - 2 * t * gg)
    S = (y * y) @ gg
    lw = -a * (S - eps) ** 2 - t * S
    w = np.exp(lw - lw.max())
    f = EA_ * (eps - S)
    sw = w.sum()
    F = (w @ f) / sw
    se = np.sqrt((w * w) @ ((f - F) ** 2)) / sw  # delta-method SE of the ratio estimator
    ess = sw**2 / (w @ w)
    return F, se, ess


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize(
    "ratio, tilt",
    [(0.0, False), (1.0, False), (2.0, False), (3.0, False), (5.0, True), (10.0, True)],
)
def test_against_monte_carlo(dim, ratio, tilt):
    g = chi2_weights_continuum(MC_EI, L, KT, MC_MODES)
    fc = np.pi**2 * MC_EI / L**2
    eps = ratio * np.pi**2 * MC_EI / (MC_EA * L**2)
    rng = np.random.default_rng(12345 + 100 * dim + int(10 * ratio))
    F_mc, se, ess = _mc_force(g, dim, MC_EA, eps, 200_000, rng, tilt)
    assert ess > 5000, f"importance sampling degenerate (ESS={ess:.0f})"
    F = mean_axial_force(g, MC_EA, L, KT, eps, dim)
    z = (F - F_mc) / se
    assert abs(z) < 5.0, (
        f"theory F/Fc0={F / fc:.5f} vs MC {F_mc / fc:.5f} +- {se / fc:.5f} (1 SE): "
        f"|diff| = {abs(z):.2f} SE exceeds the 5 SE tolerance"
    )
    if 1.0 <= ratio <= 5.0:  # the MC resolves the failure of the saddle-point approximation
        F_sp = saddle_point_axial_force(g, MC_EA, L, KT, eps, dim)
        assert abs(F_sp - F_mc) > 20 * se


# --------------------------------------------------------------------------------------------
# finite elements
# --------------------------------------------------------------------------------------------
def test_hinged_beam_matrices():
    n = 6
    Kb, G = hinged_beam_matrices(n, L, EI)
    assert Kb.shape == G.shape == (2 * n, 2 * n)
    np.testing.assert_allclose(Kb, Kb.T, atol=1e-9 * np.abs(Kb).max())
    np.testing.assert_allclose(G, G.T, atol=1e-12)
    assert np.linalg.eigvalsh(Kb).min() > 0
    assert np.linalg.eigvalsh(G).min() > 0
    # the Hermite interpolant is exact for the parabola w = x (L - x): int w'^2/2 = L^3/6 and
    # int EI w''^2 / 2 = 2 EI L
    x = np.linspace(0, L, n + 1)
    q = np.delete(np.stack([x * (L - x), L - 2 * x], axis=1).ravel(), [0, 2 * n])
    assert 0.5 * q @ G @ q == pytest.approx(L**3 / 6, rel=1e-12)
    assert 0.5 * q @ Kb @ q == pytest.approx(2 * EI * L, rel=1e-12)


def test_discrete_weights_converge_to_continuum():
    gc = chi2_weights_continuum(EI, L, KT, 10)
    errs = []
    for n in (5, 10, 20, 40):
        g = chi2_weights_discrete(*hinged_beam_matrices(n, L, EI), L, KT)
        assert g.shape == (2 * n,) and np.all(np.diff(g) <= 0)
        errs.append(np.abs(g[:3] / gc[:3] - 1))
    errs = np.array(errs)
    assert np.all(errs[-1] < 1e-5), errs[-1]
    # cubic Hermite: eigenvalue error ~ h^4, so halving h gains ~16x
    assert np.all(errs[1:] < errs[:-1] / 10), errs


@pytest.mark.parametrize("dim", [2, 3])
def test_discrete_converges_to_continuum(dim):
    eps = 3.0 * EPSC0
    Fc = continuum_axial_force(eps, EI, EA, L, KT, dim=dim)
    errs = [
        abs(discrete_axial_force(eps, *hinged_beam_matrices(n, L, EI), EA, L, KT, dim=dim) / Fc - 1)
        for n in (5, 10, 20, 40)
    ]
    assert errs[-1] < 1e-2, errs
    assert all(e2 < e1 for e1, e2 in zip(errs[:-1], errs[1:], strict=True)), errs


def test_discrete_equals_weights_route():
    Kb, G = hinged_beam_matrices(8, L, EI)
    g = chi2_weights_discrete(Kb, G, L, KT)
    eps = np.array([0.0, 2.0]) * EPSC0
    np.testing.assert_array_equal(
        discrete_axial_force(eps, Kb, G, EA, L, KT, dim=3),
        mean_axial_force(g, EA, L, KT, eps, dim=3),
    )


# --------------------------------------------------------------------------------------------
# physical limits
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_deep_postbuckling_and_tension(dim):
    F = continuum_axial_force(np.array([0.0, 50.0]) * EPSC0, EI, EA, L, KT, dim=dim) / FC0
    assert F[0] < 0, "at zero shortening the thermal undulations pull: tension"
    assert F[1] == pytest.approx(1.0, abs=0.03)


def test_no_fluctuations_is_linear_elastic():
    eps = np.array([-1e-3, 0.0, 2e-3])
    np.testing.assert_allclose(mean_axial_force([], EA, L, KT, eps), EA * eps, rtol=1e-14)
    # very small weights: F = EA (eps - <S>_0) to first order
    g = np.array([1e-9, 3e-10])
    F = mean_axial_force(g, EA, L, KT, eps, dim=3)
    np.testing.assert_allclose(F, EA * (eps - 2 * g.sum()), rtol=1e-6)


def test_shapes_and_excess_strain():
    eps = np.array([[0.0, 1.0], [3.0, 10.0]]) * EPSC0
    F = continuum_axial_force(eps, EI, EA, L, KT, n_modes=100)
    assert F.shape == eps.shape
    assert isinstance(continuum_axial_force(0.0, EI, EA, L, KT, n_modes=100), float)
    g = chi2_weights_continuum(EI, L, KT, 100)
    P = continuum_tail_power_sums(EI, L, KT, 100)
    S = mean_excess_strain(g, EA, L, KT, eps, tail_power_sums=P)
    np.testing.assert_allclose(S, eps - F / EA, rtol=1e-12)
    assert np.all(S > 0)


def test_bending_only_moments():
    g = chi2_weights_continuum(EI, L, KT, 100)
    P = continuum_tail_power_sums(EI, L, KT, 100)
    m, v = bending_only_excess_strain_moments(g, dim=3, tail_power_sums=P)
    # sum 1/n^2 = pi^2/6 and sum 1/n^4 = pi^4/90
    c = KT * L / (2 * np.pi**2 * EI)
    assert m == pytest.approx(2 * c * np.pi**2 / 6, rel=1e-12)
    assert v == pytest.approx(4 * c**2 * np.pi**4 / 90, rel=1e-12)
    # F at eps = 0 to lowest order in the coupling is -EA <S>_0: check the sign/size
    assert continuum_axial_force(0.0, EI, EA, L, KT, dim=3) > -EA * m


def test_invalid_input():
    with pytest.raises(ValueError):
        mean_axial_force([1e-3], EA, L, KT, 0.0, dim=4)
    with pytest.raises(ValueError):
        mean_axial_force([-1e-3], EA, L, KT, 0.0)
    with pytest.raises(ValueError):
        mean_axial_force([1e-3], -EA, L, KT, 0.0)
    with pytest.raises(ValueError):
        chi2_weights_discrete(np.eye(3), np.eye(2), L, KT)
    with pytest.raises(ValueError):  # tail weights too large for the series
        continuum_axial_force(0.0, EI, EA, L, KT, n_modes=1)
