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


class CondensedForce(ForceEvaluator):
    r"""Slow-DOF force with the fast axial DOFs eliminated exactly (static condensation).

    With the element strains ``eps = q_a A_a + g(s)`` linear in the fast axial DOFs ``a`` (their
    Hessian ``M = A_a D A_a^T``, ``D = diag(EA dx)``, is constant) the axial equilibrium of
    Eqs. 13-14 is solved in closed form,

    .. math:: a^* = (f_a - g D A_a^T) M^{-1}, \qquad
              N = D\,\varepsilon = g R + n_0, \quad R = D - D A_a^T M^{-1} A_a D ,

    so the transverse force of Eq. 15/17 at ``(a*, s)`` costs one strain evaluation; ``a*`` is
    reconstructed only when the state is read.  Identical to the paper's two-stage step.

    The quadratic part of each element strain is written ``x^T H_e x / 2 = |y_e|^2 / 2`` with
    ``y_e = L_e^T x`` and ``H_e = L_e L_e^T`` (rank 4 in 2D, 8 in 3D), so a force evaluation is
    two products with precomputed operators: ``[lin | y] = s [A_s | L_s] + c`` and
    ``r = b - s K_s - [N | N y] [A_s | L_s]^T``.
    """

    def __init__(self, model, fast: np.ndarray):
        super().__init__(model)
        if not (self.quadratic and self.stretch):
            raise ValueError("condensation needs the element-averaged membrane strain")
        el = model.elements
        n = model.n_red
        F = np.asarray(fast)
        S = np.setdiff1d(np.arange(n), F)
        self.fast, self.slow = F, S
        n_el, k = self.n_el, self.k
        a, H = _probe_quadratic(el)
        w, V = np.linalg.eigh(H)  # (n_el, k), (n_el, k, k)
        rank = int(np.max(np.sum(w > 1e-12 * np.abs(w).max(axis=1, keepdims=True), axis=1)))
        Lf = V[:, :, -rank:] * np.sqrt(np.clip(w[:, None, -rank:], 0.0, None))  # (n_el, k, r)
        self.r = rank
        G = model.element_gather.tocsr()
        # L blocks as one sparse (n_el k, n_el r) matrix; A as (n_el k, n_el)
        rows = np.broadcast_to(
            (np.arange(n_el)[:, None, None] * k + np.arange(k)[None, :, None]), Lf.shape
        )
        cols = np.broadcast_to(
            (np.arange(n_el)[:, None, None] * rank + np.arange(rank)[None, None, :]), Lf.shape
        )
        Lb = sp.csr_matrix(
            (Lf.ravel(), (rows.ravel(), cols.ravel())), shape=(n_el * k, n_el * rank)
        )
        Ab = sp.csr_matrix(
            (a.ravel(), (np.arange(n_el * k), np.repeat(np.arange(n_el), k))),
            shape=(n_el * k, n_el),
        )
        GA = (G.T @ Ab).toarray()  # (n_red, n_el)
        GL = (G.T @ Lb).tocsr()  # (n_red, n_el r)
        AF = GA[F]
        D = el.EA * el.length
        self.D = D
        Minv = np.linalg.inv((AF * D) @ AF.T)
        self.AFD = AF * D
        self.Minv = Minv
        self.R = np.diag(D) - self.AFD.T @ Minv @ self.AFD
        self.fF = self.f[F]
        self.n0 = self.fF @ Minv @ self.AFD
        # constants from the prescribed displacements x0
        self.lin0 = self.x0e @ Ab
        self.y0 = np.asarray(Lb.T @ self.x0e)
        Kr = self.Kr.toarray() if sp.issparse(self.Kr) else self.Kr
        KrSS = Kr[np.ix_(S, S)]
        self.rhs_S = self.f[S] - self.c[S]
        ops = sp.hstack([sp.csr_matrix(GA[S]), GL[S], sp.csr_matrix(KrSS)]).tocsr()
        self.n_lin, self.n_y = n_el, n_el * rank
        dense = ops.shape[0] * ops.shape[1] <= self.DENSE_MAX
        self.cond_dense = dense
        self.Op = ops.toarray() if dense else ops
        back = sp.vstack([sp.csr_matrix(GA[S].T), GL[S].T]).tocsr()  # (n_el + n_el r, n_S)
        self.Back = back.toarray() if dense else back
        self.Sr = (
            np.repeat(np.eye(n_el), rank, axis=0) * 0.5
            if dense
            else sp.csr_matrix(
                (
                    np.full(n_el * rank, 0.5),
                    (np.arange(n_el * rank), np.repeat(np.arange(n_el), rank)),
                ),
                shape=(n_el * rank, n_el),
            )
        )

    def _m(self, x, M):
        return x @ M if self.cond_dense else (M.T @ x.T).T

    def slow_residual(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force on the slow DOFs ``s`` (B, n_slow) at axial equilibrium, and the strains ``g``."""
        P = self._m(s, self.Op)
        nl, ny = self.n_lin, self.n_y
        y = P[:, nl : nl + ny] + self.y0
        g = P[:, :nl] + self.lin0 + self._m(y * y, self.Sr)
        N = g @ self.R + self.n0
        Ny = np.repeat(N, self.r, axis=-1) * y
        r = self.rhs_S - P[:, nl + ny :] - self._m(np.concatenate([N, Ny], axis=-1), self.Back)
        return r, g

    def fast_dofs(self, g: np.ndarray) -> np.ndarray:
        """Axial-equilibrium values of the fast DOFs for strains ``g`` (B, n_el)."""
        return (self.fF - g @ self.AFD.T) @ self.Minv


class TangentAssembler:
    r"""Batched reduced tangent stiffness ``K_t = P^T (sum_e K_e) P`` for ensemble states.

    The map ``vec(K_e) -> vec(K_t)`` is linear and fixed, so it is precomputed once as the
    sparse matrix ``Q`` (one column per element-matrix entry); a batch of tangents is then one
    sparse-dense product.  ``dense`` gives (B, n, n) arrays; :meth:`sparse` gives one CSR
    matrix per member with a shared sparsity pattern.
    """

    def __init__(self, model):
        self.model = model
        G = model.element_gather.tocsr()
        n = model.n_red
        k = 2 * model.node_dofs
        n_el = model.n_elements
        nnz = np.diff(G.indptr)
        m = int(nnz.max()) if len(nnz) else 0
        R = G.shape[0]
        cols = np.zeros((R, max(m, 1)), np.int64)
        vals = np.zeros((R, max(m, 1)))
        for p in range(m):  # m <= a few: padding of each row's nonzeros
            has = nnz > p
            idx = G.indptr[:-1][has] + p
            cols[has, p] = G.indices[idx]
            vals[has, p] = G.data[idx]
        e, i, j = np.meshgrid(np.arange(n_el), np.arange(k), np.arange(k), indexing="ij")
        ri, rj = (e * k + i).ravel(), (e * k + j).ravel()
        entry = np.arange(n_el * k * k)
        rr, cc, vv = [], [], []
        for p in range(max(m, 1)):
            for q in range(max(m, 1)):
                v = vals[ri, p] * vals[rj, q]
                keep = v != 0
                rr.append(cols[ri[keep], p] * n + cols[rj[keep], q])
                cc.append(entry[keep])
                vv.append(v[keep])
        Q = sp.csr_matrix(
            (np.concatenate(vv), (np.concatenate(rr), np.concatenate(cc))),
            shape=(n * n, n_el * k * k),
        )
        self.pattern = np.flatnonzero(np.diff(Q.indptr) > 0)  # flat (row, col) of nonzeros
        self.Qp = Q[self.pattern].tocsr()
        self.n = n
        self.fe = ForceEvaluator(model)

    def element_tangents(self, q: np.ndarray) -> np.ndarray:
        """Element tangents (B, n_el * k * k) at reduced states ``q`` (B, n)."""
        Ke = self.model.elements.tangent_stiffness(self.fe.element_dofs(q))
        return Ke.reshape(q.shape[0], -1)

    def dense(self, q: np.ndarray) -> np.ndarray:
        """Tangents (B, n, n)."""
        data = (self.Qp @ self.element_tangents(q).T).T  # (B, nnz)
        out = np.zeros((q.shape[0], self.n * self.n))
        out[:, self.pattern] = data
        return out.reshape(-1, self.n, self.n)

    def sparse(self, q: np.ndarray) -> list[sp.csc_matrix]:
        """One CSC tangent per member."""
        data = (self.Qp @ self.element_tangents(q).T).T
        r, c = np.divmod(self.pattern, self.n)
        return [sp.csc_matrix((d, (r, c)), shape=(self.n, self.n)) for d in data]
