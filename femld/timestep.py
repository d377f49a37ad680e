r"""Time-step choice: relaxation times, stability limits and a recommended ``dt`` per integrator.

The rules target a relative accuracy ``acc`` on the slowest mode (rate ``lambda_1 = 1/tau_1``),
which dominates the filament observables (98.6 % of ``<w(L/2)^2>`` for a hinged filament):

``euler-maruyama``, ``finite-axial-drag``
    stationary variance of a mode is biased by ``1/(1 - lambda dt/2)``: ``dt <= 2 acc/lambda_1``,
    and never above half the stability limit ``2/lambda_max``.
``implicit``, ``theta = 1/2`` (linear)
    the variance is exact at any ``dt`` (consistent noise); the decay rate per step errs by
    ``(lambda dt)^2 / 12``: ``dt <= sqrt(12 acc) / lambda_1``.
``implicit``, ``theta > 1/2`` (linear)
    variance bias ``(theta - 1/2) lambda dt`` (removed by ``stationary: exact``) and rate error of
    the same order: ``dt <= acc / ((theta - 1/2) lambda_1)``, and ``2 acc / lambda_1`` at most.
``implicit`` on an extensible model
    the equilibrium bias is set by the stiff stretching coupling, not by ``lambda_1``; the
    accuracy study (``benchmarks/accuracy_vs_cost.py``) measured about 2 % on ``<F>`` at the
    explicit limit, so the recommendation is the explicit one.
``metropolis``
    exact at any ``dt``; the rule is the integrator's own (``Metropolis.recommended_dt``): the
    largest ``dt`` of a factor-2 grid whose short pilot run accepts at least 60 % of the moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

__all__ = [
    "explicit_rule",
    "TimeScales",
    "time_scales",
    "recommend_dt",
    "linearised_pencil",
    "slowest_relaxation_time",
]


@dataclass(frozen=True)
class TimeScales:
    """Slowest relaxation time ``tau_1 = 1/lambda_min`` and the explicit limit ``2/lambda_max``
    of the model linearised at its initial (axially equilibrated) state."""

    tau_1: float
    lambda_min: float
    lambda_max: float

    @property
    def explicit_limit(self) -> float:
        return 2.0 / self.lambda_max


def linearised_pencil(model, stress_free: bool = False):
    """``(K, C)`` of the dynamics linearised at the initial, axially equilibrated state.

    Linear models: the reduced ``K`` and ``C``.  Extensible models with drag-free axial DOFs:
    the Schur complement of the tangent on the DOFs with drag (the axial ones condensed out,
    as the fast-axial scheme does) and the friction on those DOFs.  ``stress_free``: the linear
    stiffness of the reference instead (no prestress), for a model whose initial state is
    unstable (a filament pushed in far beyond its Euler strain has no positive rate there).
    """
    from .assembly import ForceEvaluator, effective_hessian, tangent_stiffness

    n = model.n_red
    C = model.C.toarray()
    if model.linear:
        return model.K.toarray(), C
    fast = model.fast_axial
    slow = np.setdiff1d(np.arange(n), fast)
    if stress_free:
        K = model.K.toarray()  # the reference stiffness, no prestress
        if len(fast):
            X = np.linalg.solve(K[np.ix_(fast, fast)], K[np.ix_(fast, slow)])
            K = K[np.ix_(slow, slow)] - K[np.ix_(slow, fast)] @ X
        return K, C[np.ix_(slow, slow)]
    q0 = np.zeros((1, n))
    if len(fast):  # U is quadratic in the axial DOFs at the reference: one solve equilibrates
        Kff = tangent_stiffness(model, q0[0]).toarray()[np.ix_(fast, fast)]
        q0[:, fast] += np.linalg.solve(Kff, ForceEvaluator(model).residual(q0)[:, fast].T).T
    return effective_hessian(model, q0[0])[0], C[np.ix_(slow, slow)]


def time_scales(model) -> TimeScales:
    """Extreme rates of ``K v = lambda C v`` (dense; for models up to a few thousand DOFs).

    Where the initial state is so far compressed that no rate is positive there, the rates are
    those of the stress-free reference (:func:`linearised_pencil` with ``stress_free``): the
    bending time scales that a sampler's step is measured in."""
    K, C = linearised_pencil(model)
    lam = sla.eigh(K, C, eigvals_only=True)
    if not np.any(lam > 0):
        K, C = linearised_pencil(model, stress_free=True)
        lam = sla.eigh(K, C, eigvals_only=True)
    pos = lam[lam > 0]
    lmin = float(pos.min()) if len(pos) else float("nan")
    return TimeScales(tau_1=1.0 / lmin, lambda_min=lmin, lambda_max=float(lam.max()))


def slowest_relaxation_time(model, dense_max: int = 3000) -> float | None:
    """``tau_1 = 1 / lambda_min`` of the pencil of :func:`linearised_pencil`, cheaply.

    One sparse shift-invert Lanczos solve at ``sigma = 0`` (the drag-free axial DOFs of an
    extensible model keep zero rows in ``C``, which condenses them out exactly as the Schur
    complement does); the dense :func:`time_scales` is the fallback up to ``dense_max`` DOFs.
    None when no positive rate is found (a model that is unstable at its start).
    """
    import scipy.sparse.linalg as spla

    from .assembly import ForceEvaluator, tangent_stiffness

    n = model.n_red
    with np.errstate(all="ignore"):
        try:
            if n <= 50:
                raise ValueError("small model: dense")
            if model.linear:
                K = model.K.tocsc()
            else:
                q0 = np.zeros((1, n))
                fast = model.fast_axial
                if len(fast):
                    K0 = tangent_stiffness(model, q0[0]).tocsc()
                    r = ForceEvaluator(model).residual(q0)[0, fast]
                    q0[0, fast] = spla.spsolve(K0[fast][:, fast], r)
                K = tangent_stiffness(model, q0[0]).tocsc()
            lam = spla.eigsh(
                K, k=1, M=model.C.tocsc(), sigma=0.0, which="LA", return_eigenvectors=False
            )
            lmin = float(lam[0])
            if np.isfinite(lmin) and lmin > 0:
                return 1.0 / lmin
        except Exception:  # singular or not converged: the dense path decides
            pass
        if n > dense_max:
            return None
        try:
            tau = time_scales(model).tau_1
        except Exception:  # the dense eigensolver failed too
            return None
    return tau if np.isfinite(tau) and tau > 0 else None


def recommend_dt(
    model,
    integrator: str,
    accuracy: float = 0.01,
    theta: float | None = 0.5,
    scales: TimeScales | None = None,
) -> tuple[float, str]:
    """Recommended ``dt`` and the rule that set it: the integrator's own
    :meth:`~femld.integrators.base.Integrator.recommended_dt` (see module docstring)."""
    from . import registry

    ts = scales or time_scales(model)
    cls = registry.integrators.get(integrator)
    return cls.recommended_dt(model, accuracy=accuracy, theta=theta, scales=ts)


def explicit_rule(ts: TimeScales, accuracy: float) -> tuple[float, str]:
    """The explicit step's ``dt``: the variance bias ``1/(1 - lambda dt/2)`` of the slowest mode
    below ``accuracy``, and never above half the stability limit ``2/lambda_max``."""
    bias = 2 * accuracy / ts.lambda_min
    dt = min(bias, 0.5 * ts.explicit_limit)
    return dt, ("half the stability limit" if dt < bias else "variance bias")
