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
    r"""Fast repeated evaluation of ``r(q) = f - P^T grad U(P q + x0)`` for an ensemble.

    With the element-averaged membrane strain (or no stretching at all) the element energy is
    ``U_e = x^T K_b x / 2 + EA dx eps^2 / 2`` with ``eps = a . x + x^T H x / 2`` exactly
    quadratic in the element DOFs ``x``.  ``K_b``, ``a`` and ``H`` are read off the element
    once (by exact polynomial probing of :meth:`axial_strain`), so that the residual is a few
    dense (small models) or sparse products in reduced coordinates:

    .. math:: r = f - K_r q - c - G^Tig[EA\,dx\,arepsilon\,(a + H x)ig].

    Other element types fall back to their own ``internal_force``.
    """

    DENSE_MAX = 250_000  # entries of a dense operator before switching to sparse

    def __init__(self, model):
        self.model = model
        el = model.elements
        G = model.element_gather.tocsr()
        self.k = 2 * model.node_dofs
        self.n_el = model.n_elements
        self.x0e = model.x0[model.dofmap.ravel()]
        nk = self.n_el * self.k
        self.dense = nk * max(model.n_red, nk) <= self.DENSE_MAX
        self.G = G.toarray() if self.dense else G
        self.GT = self.G.T.copy() if self.dense else G.T.tocsr()
        self.f = model.f
        self.quadratic = el.EA is None or getattr(el, "membrane", None) == "averaged"
        if not self.quadratic:
            return
        Kb = _block_diag(el.bending_stiffness())
        Kr = (G.T @ Kb @ G).tocsr()
        self.Kr = Kr.toarray() if self.dense else Kr
        self.c = np.asarray(G.T @ (Kb @ self.x0e))
        self.stretch = el.EA is not None
        if self.stretch:
            a, H = _probe_quadratic(el)
            self.EAh = el.EA * el.length
            self.a = a
            Hb = _block_diag(H)
            self.H = Hb.toarray() if self.dense else Hb.tocsr()
            rows = np.arange(nk)
            cols = np.repeat(np.arange(self.n_el), self.k)
            A = sp.csr_matrix((a.ravel(), (rows, cols)), shape=(nk, self.n_el))
            S = sp.csr_matrix((np.full(nk, 0.5), (rows, cols)), shape=(nk, self.n_el))
            self.A = A.toarray() if self.dense else A
            self.S = S.toarray() if self.dense else S  # sums each element block, times 1/2
            self.a_flat = a.ravel()

    def _mul(self, x: np.ndarray, M) -> np.ndarray:
        """``x @ M`` for a dense or sparse ``M`` (x has a leading ensemble axis)."""
        return x @ M if self.dense else (M.T @ x.T).T

    def element_dofs(self, q: np.ndarray) -> np.ndarray:
        """Element DOFs (B, n_el, 2nd) of reduced states ``q`` (B, n_red)."""
        xe = self._mul(q, self.GT) + self.x0e
        return xe.reshape(q.shape[:-1] + (self.n_el, self.k))

    def residual(self, q: np.ndarray) -> np.ndarray:
        """External minus internal force in reduced coordinates, shape (B, n_red)."""
        B = q.shape[0]
        if not self.quadratic:
            fe = self.model.elements.internal_force(self.element_dofs(q))
            return self.f - self._mul(fe.reshape(B, -1), self.G)
        r = self.f - self.c - self._mul(q, self.Kr)
        if self.stretch:
            xe = self._mul(q, self.GT) + self.x0e
            Hx = self._mul(xe, self.H)
            eps = self._mul(xe, self.A) + self._mul(xe * Hx, self.S)
            N = np.repeat(self.EAh * eps, self.k, axis=-1)
            r -= self._mul(N * (self.a_flat + Hx), self.G)
        return r


def _probe_quadratic(el) -> tuple[np.ndarray, np.ndarray]:
    """Exact gradient ``a`` and Hessian ``H`` of the quadratic ``el.axial_strain`` at zero."""
    n_el = el.n_el
    k = 2 * el.node_dofs
    E = np.eye(k)
    fp = el.axial_strain(np.broadcast_to(E[:, None, :], (k, n_el, k)).copy())  # (k, n_el)
    fm = el.axial_strain(np.broadcast_to(-E[:, None, :], (k, n_el, k)).copy())
    a = 0.5 * (fp - fm).T  # (n_el, k)
    diag = (fp + fm).T  # H_ii
    H = np.zeros((n_el, k, k))
    H[:, np.arange(k), np.arange(k)] = diag
    for i in range(k):  # k(k-1)/2 probes on all elements at once
        for j in range(i + 1, k):
            fij = el.axial_strain(np.broadcast_to((E[i] + E[j])[None, :], (n_el, k)).copy())
            hij = fij - a[:, i] - a[:, j] - 0.5 * (diag[:, i] + diag[:, j])
            H[:, i, j] = H[:, j, i] = hij
    return a, H
