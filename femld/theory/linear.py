r"""Exact references for linear scenes: discrete stationary covariances and continuum values.

For the linear model ``C dq = (-K q + f) dt + dW`` with ``<dW dW^T> = Q dt``:

* continuous time: ``A Sigma + Sigma A^T + C^-1 Q C^-1 = 0``, ``A = -C^-1 K``; with the
  consistent noise ``Q = 2 kT C`` the solution is ``Sigma = kT K^-1`` exactly;
* Euler-Maruyama with step ``dt``: ``q' = M q + b + D z``, ``M = I - dt C^-1 K``,
  ``D D^T = dt C^-1 Q C^-1``, stationary ``Sigma = M Sigma M^T + D D^T`` (discrete Lyapunov);
* the mean is ``mu = K^-1 f`` in both cases (EM is unbiased in the mean for linear drift).

Continuum references (Eq. 5 and Green's functions ``kT G(x, x)`` of ``EI w'''' = f``).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..noise import noise_generator

__all__ = [
    "stationary_covariance",
    "em_stationary_covariance",
    "chain_stationary_covariance",
    "stationary_mean",
    "linear_functional_moments",
    "midpoint_w2_exact",
    "mode_sum_w2",
    "continuum_w2",
]


def _dense(model):
    if not model.linear:
        raise ValueError("exact linear theory needs a linear scene (no material.EA)")
    K = model.K.toarray()
    C = model.C.toarray()
    S = noise_generator(model).toarray()
    return K, C, S @ S.T


def stationary_mean(model) -> np.ndarray:
    """Mean reduced state ``K^-1 f`` (zeros without loads)."""
    return np.linalg.solve(model.K.toarray(), model.f)


def stationary_covariance(model) -> np.ndarray:
    """Continuous-time stationary covariance of ``q`` for the model's bath and noise."""
    K, C, Q = _dense(model)
    Ci = np.linalg.inv(C)
    A = -Ci @ K
    Sigma = sla.solve_continuous_lyapunov(A, -(Ci @ Q @ Ci))
    return 0.5 * (Sigma + Sigma.T)


def em_stationary_covariance(model, dt: float) -> np.ndarray:
    """Exact stationary covariance of the Euler-Maruyama chain with step ``dt``."""
    K, C, Q = _dense(model)
    Ci = np.linalg.inv(C)
    M = np.eye(len(K)) - dt * Ci @ K
    if np.max(np.abs(np.linalg.eigvals(M))) >= 1.0:
        raise ValueError(f"dt = {dt} is beyond the Euler-Maruyama stability limit")
    Sigma = sla.solve_discrete_lyapunov(M, dt * Ci @ Q @ Ci)
    return 0.5 * (Sigma + Sigma.T)


def chain_stationary_covariance(integrator) -> np.ndarray:
    """Exact stationary covariance of any linear one-step chain ``q' = M q + b + D z``.

    Works for every integrator exposing ``step_matrices()`` (Euler-Maruyama, implicit):
    ``Sigma = M Sigma M^T + D D^T`` (discrete Lyapunov equation).
    """
    M, _, D = integrator.step_matrices()
    if D is None:
        return np.zeros_like(M)
    if np.max(np.abs(np.linalg.eigvals(M))) >= 1.0:
        raise ValueError("the chain is unstable: no stationary distribution")
    Sigma = sla.solve_discrete_lyapunov(M, D @ D.T)
    return 0.5 * (Sigma + Sigma.T)


def linear_functional_moments(model, a_full: np.ndarray, Sigma: np.ndarray, mu=None):
    """Mean and variance of ``a . x`` with ``x = P q + x0``, ``q ~ N(mu, Sigma)``."""
    a_red = model.P.T @ a_full
    mu = stationary_mean(model) if mu is None else mu
    mean = float(a_full @ (model.P @ mu + model.x0))
    return mean, float(a_red @ Sigma @ a_red)


def midpoint_w2_exact(model, Sigma: np.ndarray, filament: int = 0) -> float:
    """Exact ``<w_mid^2>`` (variance plus squared mean) of the midpoint node, per direction."""
    from ..observables import midpoint_selectors

    vals = []
    for a in midpoint_selectors(model, filament):
        mean, var = linear_functional_moments(model, a, Sigma)
        vals.append(var + mean**2)
    return float(np.mean(vals))


def mode_sum_w2(x: float, L: float, EI: float, kT: float, n_modes: int = 100000) -> float:
    """Eq. 5: ``sum_n 2 kT L^3 sin^2(n pi x/L) / (pi^4 n^4 EI)`` (hinged-hinged, continuum).

    The truncation error is below ``2 kT L^3 / (3 pi^4 EI n_modes^3)``.
    """
    n = np.arange(1, n_modes + 1, dtype=float)
    return float(np.sum(2 * kT * L**3 * np.sin(n * np.pi * x / L) ** 2 / (np.pi**4 * n**4 * EI)))


def continuum_w2(bc: str, x: float, L: float, EI: float, kT: float) -> float:
    r"""Continuum ``<w(x)^2> = kT G(x, x)`` for a beam with end conditions ``bc``.

    ``bc`` is one of ``hinged-hinged`` (``a^2 b^2 / (3 EI L)``), ``clamped-clamped``
    (``a^3 b^3 / (3 EI L^3)``), ``clamped-free`` (cantilever, ``x^3 / (3 EI)``) and
    ``clamped-hinged`` (``a^3 b^2 (3L + a) / (12 EI L^3)``), with ``a = x`` and ``b = L - x``.
    Hermite elements are nodally exact for point loads, so the consistent-noise FEM variance at
    a node equals this value exactly.
    """
    a, b = x, L - x
    g = {
        "hinged-hinged": a**2 * b**2 / (3 * EI * L),
        "clamped-clamped": a**3 * b**3 / (3 * EI * L**3),
        "clamped-free": x**3 / (3 * EI),
        "clamped-hinged": a**3 * b**2 * (3 * L + a) / (12 * EI * L**3),
    }
    if bc not in g:
        raise ValueError(f"unknown bc {bc!r}; known: {sorted(g)}")
    return kT * g[bc]
