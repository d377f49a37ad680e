"""Vectorised assembly of internal forces and tangent stiffness in reduced coordinates.

All element work is one call on the whole element batch; scattering to the reduced DOFs is one
sparse product with the precomputed ``Model.element_gather`` matrix (rows: stacked element
DOFs, columns: free DOFs).  No Python loop runs over elements.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["internal_force", "tangent_stiffness", "total_energy"]


def _element_dofs(model, q: np.ndarray) -> np.ndarray:
    return model.element_dofs(model.full(q))


def internal_force(model, q: np.ndarray) -> np.ndarray:
    """``P^T grad U(P q + x0)`` for ``q`` of shape (..., n_red)."""
    fe = model.elements.internal_force(_element_dofs(model, q))
    flat = fe.reshape(-1, fe.shape[-2] * fe.shape[-1])
    out = (model.element_gather.T @ flat.T).T
    return out.reshape(q.shape)


def tangent_stiffness(model, q: np.ndarray) -> sp.csc_matrix:
    """Reduced Hessian ``P^T (d^2 U / dx^2) P`` at one state ``q`` (n_red,)."""
    Ke = model.elements.tangent_stiffness(_element_dofs(model, q))
    blk = _block_diag(Ke)
    G = model.element_gather
    return (G.T @ blk @ G).tocsc()


def _block_diag(Ke: np.ndarray) -> sp.csr_matrix:
    n_el, k, _ = Ke.shape
    base = np.arange(n_el)[:, None, None] * k
    rows = np.broadcast_to(base + np.arange(k)[None, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(base + np.arange(k)[None, None, :], Ke.shape).ravel()
    return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n_el * k, n_el * k))


def total_energy(model, q: np.ndarray) -> np.ndarray:
    """Elastic energy minus the work of the external loads, per ensemble member."""
    x = model.full(q)
    U = model.elements.energy(model.element_dofs(x)).sum(-1)
    return U - x @ model.f_full


class ForceEvaluator:
    """Fast repeated evaluation of ``f - P^T grad U(P q + x0)`` for an ensemble of states.

    The gather ``q -> x[dofmap]`` and the scatter back are one dense (small models) or sparse
    product each, precomputed once; the element batch does the physics in one vectorised call.
    """

    DENSE_MAX = 4_000_000  # entries of the dense gather matrix

    def __init__(self, model):
        self.model = model
        G = model.element_gather
        self.shape = (model.n_elements, 2 * model.node_dofs)
        self.x0e = model.x0[model.dofmap.ravel()]
        self.dense = G.shape[0] * G.shape[1] <= self.DENSE_MAX
        self.G = G.toarray() if self.dense else G.tocsr()
        self.GT = self.G.T.copy() if self.dense else self.G.T.tocsr()
        self.f = model.f

    def element_dofs(self, q: np.ndarray) -> np.ndarray:
        """Element DOFs (B, n_el, 2nd) of reduced states ``q`` (B, n_red)."""
        xe = q @ self.GT if self.dense else (self.G @ q.T).T
        return (xe + self.x0e).reshape(q.shape[:-1] + self.shape)

    def residual(self, q: np.ndarray) -> np.ndarray:
        """External minus internal force in reduced coordinates, shape (B, n_red)."""
        fe = self.model.elements.internal_force(self.element_dofs(q))
        flat = fe.reshape(q.shape[0], -1)
        fi = flat @ self.G if self.dense else (self.GT @ flat.T).T
        return self.f - fi
