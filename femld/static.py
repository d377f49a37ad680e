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
import scipy.sparse.linalg as spla

from .assembly import internal_force, tangent_stiffness, total_energy

__all__ = ["solve_static", "StaticResult", "ConvergenceError"]


class ConvergenceError(RuntimeError):
    """Newton's method did not reach the requested tolerance."""


@dataclass
class StaticResult:
    q: np.ndarray
    iterations: int
    residual: float


def solve_static(model, q0=None, tol: float = 1e-10, max_iter: int = 50) -> StaticResult:
    """Static equilibrium of ``model``.

    Parameters
    ----------
    q0 : ndarray, optional
        Starting point for Newton (default: the undeformed state).
    tol : float
        Relative tolerance on the residual norm (relative to the load scale).
    """
    if model.linear:
        q = spla.spsolve(model.K.tocsc(), model.f)
        r = model.f - model.K @ q
        return StaticResult(np.atleast_1d(q), 1, float(np.linalg.norm(r)))
    q = model.initial_q() if q0 is None else np.array(q0, float)
    f = model.f
    scale = max(np.linalg.norm(f), np.linalg.norm(internal_force(model, np.zeros_like(q))), 1e-300)
    eq = None
    if len(model.axial_dofs) and not getattr(model.elements, "quadratic_strain", True):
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
        if rn <= tol * scale:
            return StaticResult(q, it - 1, float(rn))
        dq = spla.spsolve(tangent_stiffness(model, q), r)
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
