"""Zero-temperature static equilibrium: direct solve (linear path) or Newton (full model).

Equilibrium of ``U(P q + x0) - f_ext . x``: the residual is ``r(q) = f - P^T grad U``.
The linear path solves ``K q = f`` with one sparse factorisation (``f`` already holds
``-P^T K x0`` for prescribed displacements).  The nonlinear path runs Newton's method on the
full model with the exact tangent and a backtracking line search on the total energy;
convergence is quadratic near a regular solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .assembly import internal_force, tangent_stiffness, total_energy
from .errors import ConvergenceError
from .linalg import sparse_solve
from .threads import limit

__all__ = [
    "solve_static",
    "StaticResult",
    "ConvergenceError",
    "stable_minimum",
    "descend",
    "STABILITY_MAX_DOFS",
]


@dataclass
class StaticResult:
    q: np.ndarray
    iterations: int
    residual: float


def solve_static(model, q0=None, tol: float = 1e-10, max_iter: int = 50) -> StaticResult:
    """Static equilibrium of ``model``, under the one thread policy (:mod:`femld.threads`).

    Parameters
    ----------
    q0 : ndarray, optional
        Starting point for Newton (default: the undeformed state).
    tol : float
        Relative tolerance on the residual norm (relative to the load scale).
    """
    with limit(model.n_red):
        return _solve_static(model, q0, tol, max_iter)


def _solve_static(model, q0, tol: float, max_iter: int) -> StaticResult:
    if model.linear:
        q = _solve(model.K, model.f, "the stiffness matrix")
        r = model.f - model.K @ q
        return StaticResult(np.atleast_1d(q), 1, float(np.linalg.norm(r)))
    q = model.initial_q() if q0 is None else np.array(q0, float)
    f = model.f
    scale = max(np.linalg.norm(f), np.linalg.norm(internal_force(model, np.zeros_like(q))), 1e-300)
    eq = None
    if len(model.axial_dofs) and not model.elements.quadratic_strain:
        from .assembly import FastEquilibrium

        # co-rotational frame: the energy is not quadratic in the stiff axial DOFs, and a
        # Newton step that bends the filament stretches it by O(step^2); re-equilibrating
        # the axial DOFs at every trial point keeps the line search on the bending energy
        # (from the straight state the plain search stalls once EA L^2 / EI >~ 1e6)
        eq = FastEquilibrium(model, model.axial_dofs)
        # at large rotations the axial forces carry a rounding floor of ~1e-16 EA per DOF
        scale = max(scale, 1e-4 * float(np.max(model.elements.EA)))
    for it in range(1, max_iter + 1):
        r = f - internal_force(model, q)
        rn = np.linalg.norm(r)
        if rn <= max(tol * scale, _rounding_floor(model, q)):
            return StaticResult(q, it - 1, float(rn))
        dq = _solve(_newton_matrix(model, q), r, f"the tangent at Newton iteration {it}")
        E0 = total_energy(model, q)
        alpha = 1.0
        while alpha > 1e-6:
            qn = q + alpha * dq
            if eq is not None:
                try:
                    qn = eq.solve(qn[None])[0][0]
                except ConvergenceError:
                    alpha *= 0.5
                    continue
            if (
                total_energy(model, qn) <= E0 + 1e-12 * abs(E0)
                or np.linalg.norm(f - internal_force(model, qn)) < rn
            ):
                break
            alpha *= 0.5
        q = qn
    r = f - internal_force(model, q)
    rn = float(np.linalg.norm(r))
    if rn <= tol * scale * 1e3:
        return StaticResult(q, max_iter, rn)
    raise ConvergenceError(
        f"Newton did not converge in {max_iter} iterations (residual {rn:.3g}, scale {scale:.3g})"
    )


def _solve(K, r: np.ndarray, what: str) -> np.ndarray:
    """``K^-1 r``; a singular ``K`` (a mechanism or a buckling point) is a ConvergenceError."""
    try:
        return sparse_solve(K, r)
    except RuntimeError as e:
        raise ConvergenceError(
            f"static equilibrium: {what} is singular ({e}); the structure has a zero-energy "
            "mode there (a mechanism, or a load at a buckling point)"
        ) from None


def _rounding_floor(model, q) -> float:
    """Residual norm below which Newton cannot go: the assembled forces are sums of element
    forces of size ``max|f_e|``, each rounded to ``eps``, so the residual carries
    ``~ eps max|f_e| sqrt(n)`` of rounding (a prestressed stiff filament: element forces of
    order its tension, a residual of order ``eps EA`` in its strain); 100 times that."""
    fe = model.elements.internal_force(model.element_dofs(model.full(np.asarray(q)[None])))
    return 100.0 * np.finfo(float).eps * float(np.abs(fe).max()) * np.sqrt(model.n_red)


def _newton_matrix(model, q):
    """The tangent, shifted by ``1e-12 max|K_ii|`` where the rigid motions are free
    (``rigid_modes: brownian``): the residual of a translation-invariant energy has no
    component along them, so the shift only keeps the factorisation regular."""
    K = tangent_stiffness(model, q)
    if model.brownian:
        import scipy.sparse as sp

        K = K + 1e-12 * float(np.abs(K.diagonal()).max()) * sp.identity(K.shape[0], format="csr")
    return K.tocsc()


#: free DOFs up to which athermal equilibria are checked for stability (dense eigenvalues)
STABILITY_MAX_DOFS = 1500


def lowest_mode(model, q: np.ndarray) -> tuple[float, np.ndarray, bool] | None:
    """Softest mode of the reduced tangent stiffness at ``q`` (the constant ``K`` on the
    linear path): ``(lambda_min, v_min, stable)``, ``stable`` when ``lambda_min`` is not below
    the rounding of the spectrum's scale (a minimum; a saddle has ``lambda_min < 0``).  None
    above :data:`STABILITY_MAX_DOFS` free DOFs (a dense eigensolve)."""
    if model.n_red > STABILITY_MAX_DOFS:
        return None
    K = (model.K if model.linear else tangent_stiffness(model, q)).toarray()
    lam, V = np.linalg.eigh(0.5 * (K + K.T))
    return float(lam[0]), V[:, 0], bool(lam[0] >= -1e-9 * np.abs(lam).max())


def stable_minimum(model, q: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """``q`` itself when it is a local energy minimum, else a nearby minimum: a saddle is left
    along its softest mode, both ways, for the lower of the two neighbouring minima (used by
    :func:`femld.networks.shear.athermal_response` and :mod:`femld.start`); unchecked above
    :data:`STABILITY_MAX_DOFS` free DOFs."""
    mode = None if model.linear else lowest_mode(model, q)
    if mode is None or mode[2]:
        return q
    v = mode[1]
    # a kick of 1e-3 of the model size at the largest node motion: far beyond rounding
    amp = 1e-3 * float(np.ptp(model.X, axis=0).max()) / np.abs(v).max()
    best, E_best = q, np.inf
    for sign in (1.0, -1.0):
        qm = descend(model, q + sign * amp * v, tol)
        E = float(total_energy(model, qm[None])[0])
        if E < E_best:
            best, E_best = qm, E
    return best


def descend(model, q: np.ndarray, tol: float, max_iter: int = 300) -> np.ndarray:
    """Newton with the Hessian shifted positive definite and an energy line search: descends
    to a local minimum from a start near a saddle (dense; small models)."""
    f = model.f
    scale = max(np.linalg.norm(f), np.linalg.norm(internal_force(model, np.zeros_like(q))), 1e-300)
    E = float(total_energy(model, q[None])[0])
    for _ in range(max_iter):
        r = f - internal_force(model, q)
        K = tangent_stiffness(model, q).toarray()
        lam, V = np.linalg.eigh(0.5 * (K + K.T))
        if np.linalg.norm(r) <= tol * scale and lam[0] > 0:
            break
        mu = max(0.0, -lam[0]) + 1e-6 * np.abs(lam).max()
        dq = V @ ((V.T @ r) / (lam + mu))
        alpha = 1.0
        while alpha > 1e-10:
            qt = q + alpha * dq
            Et = float(total_energy(model, qt[None])[0])
            if Et <= E + 1e-12 * abs(E):
                break
            alpha *= 0.5
        q, E = qt, Et
    return q
