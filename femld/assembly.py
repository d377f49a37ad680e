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
