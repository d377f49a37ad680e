"""Vectorised assembly of internal forces and tangent stiffness in reduced coordinates.

All element work is one call on the whole element batch; scattering to the reduced DOFs is one
sparse product with the precomputed ``Model.element_gather`` matrix (rows: stacked element
DOFs, columns: free DOFs).  No Python loop runs over elements.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import ConvergenceError, ModelError
from .linalg import sparse_lu

__all__ = [
    "internal_force",
    "tangent_stiffness",
    "effective_hessian",
    "total_energy",
    "ForceEvaluator",
    "CondensedForce",
    "FastEquilibrium",
    "TangentAssembler",
]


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


def effective_hessian(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    r"""Dense Hessian of ``U_eff`` on the slow DOFs at one state ``q`` (n_red,), with the
    drag-free DOFs ``F = model.fast_axial`` condensed out (the Schur complement)

    .. math:: H = K_{ss} - K_{sF} K_{FF}^{-1} K_{Fs}, \qquad X = K_{FF}^{-1} K_{Fs},

    and ``X`` (the fast response to a slow displacement is ``-X ds``; None without fast DOFs).
    Slow DOFs are the others, in increasing order.  [force / length for translations]
    """
    K = tangent_stiffness(model, q).toarray()
    F = model.fast_axial
    if not len(F):
        return K, None
    S = np.setdiff1d(np.arange(model.n_red), F)
    X = np.linalg.solve(K[np.ix_(F, F)], K[np.ix_(F, S)])
    return K[np.ix_(S, S)] - K[np.ix_(S, F)] @ X, X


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

    .. math:: r = f - K_r q - c - G^T\big[EA\,dx\,\varepsilon\,(a + H x)\big].

    Other element types, and elements whose strain is not quadratic (``quadratic_strain``
    False: the co-rotational frame), fall back to their own ``internal_force``.
    """

    DENSE_MAX = 250_000  # entries of a dense operator before switching to sparse

    def __init__(self, model):
        self.model = model
        el = model.elements
        G = model.element_gather.tocsr()
        self.k = 2 * model.node_dofs
        self.n_el = model.n_elements
        self.x0e = model.x0[model.dofmap.ravel()]
        if model.element_offset is not None:  # periodic images, spring pre-stretch
            self.x0e = self.x0e + model.element_offset.ravel()
        nk = self.n_el * self.k
        self.dense = nk * max(model.n_red, nk) <= self.DENSE_MAX
        self.G = G.toarray() if self.dense else G
        self.GT = self.G.T.copy() if self.dense else G.T.tocsr()
        # the external load alone: the prescribed displacements x0 enter through the element
        # DOFs (``c`` below); ``model.f`` of a linear model already holds ``-P^T K x0``
        self.f = np.asarray(model.P.T @ model.f_full)
        self.quadratic = el.quadratic_strain and (el.EA is None or el.membrane == "averaged")
        if not self.quadratic:
            return
        Kb = _block_diag(el.bending_stiffness())
        Kr = (G.T @ Kb @ G).tocsr()
        self.Kr = Kr.toarray() if self.dense else Kr
        self._Kb = Kb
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

    def rebind(self, model) -> None:
        """Evaluate from now on for ``model``, the model this evaluator was built for under
        another imposed strain (:meth:`femld.model.Model.at_strain`, the same structure):
        refresh the prescribed element DOFs and the constant they load the force with."""
        self.model = model
        x0e = model.x0[model.dofmap.ravel()]
        if model.element_offset is not None:
            x0e = x0e + model.element_offset.ravel()
        self.x0e = x0e
        if self.quadratic:
            self.c = np.asarray(model.element_gather.T @ (self._Kb @ x0e))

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

    With the element strains ``eps = q_a A_a + g(s)`` linear in the fast DOFs ``a``, and the
    quadratic part ``q K_r q^T / 2`` of the energy coupling them through ``K_FF`` and ``K_FS``,
    the Hessian ``M = K_FF + A_a D A_a^T`` (``D = diag(EA dx)``) is constant.  ``K_FF`` and
    ``K_FS`` are zero for axial DOFs and nonzero for drag-free twist DOFs, through the torsion
    and the twist-bend coupling.  The equilibrium of Eqs. 13-14 is then solved in closed form,

    .. math:: a^* = (f_a - c_a - s K_{SF} - g D A_a^T) M^{-1}, \qquad
              N = D\,\varepsilon = g R + n_0 - s W, \quad R = D - D A_a^T M^{-1} A_a D ,

    with ``W = K_SF M^-1 A_a D``.  The slow force uses the Schur complement
    ``K_SS - K_SF M^-1 K_FS`` and the extra term ``g W^T``.  So the transverse force of
    Eq. 15/17 at ``(a*, s)`` costs one strain evaluation, and ``a*`` is reconstructed only when
    the state is read.  Identical to the paper's two-stage step.

    The quadratic part of each element strain is written ``x^T H_e x / 2 = |y_e|^2 / 2`` with
    ``y_e = L_e^T x`` and ``H_e = L_e L_e^T`` (rank 4 in 2D, 8 in 3D), so a force evaluation is
    two products with precomputed operators: ``[lin | y] = s [A_s | L_s] + c`` and
    ``r = b - s K_s + g W^T - [N | N y] [A_s | L_s]^T``.

    **Elements with a non-quadratic strain** (``quadratic_strain`` False, the co-rotational
    frame): the axial equilibrium ``r_a(a, s) = 0`` has no closed form, and
    :meth:`slow_residual` solves it by Newton's method on the fast block
    (:class:`FastEquilibrium`), warm-started from the fast values of the previous call (or of
    :meth:`warm_start`).  It then returns the slow residual and the fast values themselves in
    place of the strains ``g``, and :meth:`fast_dofs` hands them back unchanged, so the
    integrators use both paths alike.

    Parameters
    ----------
    model : Model
    fast : ndarray of int
        Reduced indices of the fast (drag-free) DOFs.
    strain_tol, max_iter : float, int
        Newton tolerance and iteration cap of the non-quadratic path (see
        :class:`FastEquilibrium`).
    """

    def rebind(self, model) -> None:
        if not self.generic:
            # its constants (lin0, y0, rhs_S) are built once from the prescribed DOFs
            raise ModelError(
                "the condensed fast-axial force of the fixed frame does not follow an imposed "
                "strain; time-dependent strain protocols use the implicit integrator"
            )
        super().rebind(model)
        self.equilibrium.rebind(model)

    def __init__(self, model, fast: np.ndarray, strain_tol: float = 1e-12, max_iter: int = 30):
        super().__init__(model)
        n = model.n_red
        F = np.asarray(fast, dtype=np.int64)
        S = np.setdiff1d(np.arange(n), F)
        self.fast, self.slow = F, S
        self.generic = not model.elements.quadratic_strain
        if self.generic:
            if model.elements.EA is None:
                raise ValueError("condensation needs extensible elements (material.EA)")
            self.equilibrium = FastEquilibrium(model, F, strain_tol, max_iter)
            self._q = None  # last state (B, n_red), the next Newton start
            return
        if not (self.quadratic and self.stretch):
            raise ValueError("condensation needs the element-averaged membrane strain")
        el = model.elements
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
        Kr = self.Kr.toarray() if sp.issparse(self.Kr) else self.Kr
        KFF, KSF = Kr[np.ix_(F, F)], Kr[np.ix_(S, F)]
        Minv = np.linalg.inv(KFF + (AF * D) @ AF.T)
        self.AFD = AF * D
        self.Minv = Minv
        self.R = np.diag(D) - self.AFD.T @ Minv @ self.AFD
        self.fF = self.f[F] - self.c[F]
        self.n0 = self.fF @ Minv @ self.AFD
        # fast DOFs with bending stiffness (drag-free twist) couple to the slow ones
        self.coupled = bool(np.any(KSF))
        self.KSF = KSF
        KSF_Minv = KSF @ Minv  # (n_S, n_F)
        W = KSF_Minv @ self.AFD  # (n_S, n_el)
        self.WT = W.T.copy()
        # constants from the prescribed displacements x0
        self.lin0 = self.x0e @ Ab
        self.y0 = np.asarray(Lb.T @ self.x0e)
        KrSS = Kr[np.ix_(S, S)] - KSF_Minv @ KSF.T
        self.rhs_S = self.f[S] - self.c[S] - self.fF @ KSF_Minv.T
        blocks = [sp.csr_matrix(GA[S]), GL[S], sp.csr_matrix(KrSS)]
        if self.coupled:
            blocks.append(sp.csr_matrix(W))
        ops = sp.hstack(blocks).tocsr()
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

    def warm_start(self, a: np.ndarray) -> None:
        """Start the next Newton solve (non-quadratic path) from fast values ``a`` (B, n_fast).

        Integrators call it with the fast values stored in the state, so that a run continued
        from a state repeats the uninterrupted run exactly.  No effect on the quadratic path.
        """
        if not self.generic:
            return
        a = np.asarray(a, float)
        q = np.zeros((a.shape[0], self.model.n_red))
        q[:, self.fast] = a
        self._q = q

    def slow_residual(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Force on the slow DOFs ``s`` (B, n_slow) at axial equilibrium, and the strains ``g``.

        On the non-quadratic path the second value is the equilibrium fast DOFs (B, n_fast).
        """
        if self.generic:
            B = s.shape[0]
            if self._q is None or self._q.shape[0] != B:
                q = np.zeros((B, self.model.n_red))
            else:
                q = self._q.copy()
            q[:, self.slow] = s
            q, r = self.equilibrium.solve(q)
            self._q = q
            return r[:, self.slow], q[:, self.fast]
        P = self._m(s, self.Op)
        nl, ny = self.n_lin, self.n_y
        y = P[:, nl : nl + ny] + self.y0
        g = P[:, :nl] + self.lin0 + self._m(y * y, self.Sr)
        N = g @ self.R + self.n0
        ns = len(self.slow)
        r = self.rhs_S - P[:, nl + ny : nl + ny + ns]
        if self.coupled:
            N = N - P[:, nl + ny + ns :]
            r = r + g @ self.WT
        Ny = np.repeat(N, self.r, axis=-1) * y
        r = r - self._m(np.concatenate([N, Ny], axis=-1), self.Back)
        return r, g

    def fast_dofs(self, g: np.ndarray, s: np.ndarray | None = None) -> np.ndarray:
        """Equilibrium values of the fast DOFs for strains ``g`` (B, n_el) and slow DOFs ``s``
        (B, n_slow); ``s`` is needed when the fast DOFs couple to the slow ones through the
        bending stiffness (drag-free twist).

        On the non-quadratic path ``g`` already holds them (see :meth:`slow_residual`).
        """
        if self.generic:
            return g
        rhs = self.fF - g @ self.AFD.T
        if self.coupled:
            if s is None:
                raise ValueError("fast_dofs needs the slow DOFs s: the fast DOFs couple to them")
            rhs = rhs - s @ self.KSF
        return rhs @ self.Minv


class FastEquilibrium:
    r"""Newton's method for the equilibrium of the fast DOFs with the other DOFs frozen.

    Solves ``r_F(q) = 0`` for ``q_F`` (``r = f - P^T grad U``, ``F`` the fast set) for every
    ensemble member at once:

    .. math:: q_F \leftarrow q_F + \alpha\, K_{FF}(q)^{-1}\, r_F(q),

    with ``K_FF`` the exact tangent restricted to the fast block.  Used where the element energy
    is not quadratic in the fast DOFs (the co-rotational frame); convergence is quadratic.

    * The tangent of an iteration is kept for the next one while it contracts the residual
      tenfold (an integrator's warm start is close, so ``K_FF`` barely changes); a member that
      contracts less gets a fresh tangent.  A step of the integrators costs about four force
      evaluations, two energy evaluations and one tangent.
    * ``alpha`` starts at 1 and is halved until the energy decreases (Armijo) or, close to
      equilibrium (residual below ``1e-6 EA``), the norm of ``r_F`` falls tenfold.  Where
      ``K_FF`` is indefinite (far from equilibrium) the direction is ``(K_FF + mu I)^-1 r_F``
      with ``mu`` shifting the spectrum positive.  The fast equilibrium is an energy minimum,
      so a start far from it (a large prescribed rotation, a wild implicit step) converges
      too.

    A member has converged when ``max |r_F| <= strain_tol * max(EA)``: a fast residual is an
    axial force, so this bounds the strain error by ``strain_tol`` (or when it has fallen to
    ``1e-13`` of its starting value, the rounding floor of a start far off).  The test comes
    before each update and converged members are left untouched, so a state already in
    equilibrium comes back bit for bit (runs do not depend on how they are split).  Members
    with non-finite DOFs are left as they are (a blow-up is the integrator's to report).

    Parameters
    ----------
    model : Model
    fast : ndarray of int
        Reduced indices of the DOFs to equilibrate.
    strain_tol : float
        Tolerance on the strain (dimensionless), default ``1e-12``.
    max_iter : int
        Iteration cap; :class:`femld.static.ConvergenceError` is raised beyond it.
    """

    # fast DOFs up to which K_FF is factorised densely, batched over members; above, K_FF
    # (banded: fast DOFs couple only along a segment) is cheaper by sparse LU
    DENSE_MAX = 96
    MIN_STEP = 2.0**-30  # smallest line-search factor
    KEEP_MAX = 4_000_000  # floats of kept inverse tangents (B n_fast^2) before not keeping them

    def __init__(self, model, fast: np.ndarray, strain_tol: float = 1e-12, max_iter: int = 30):
        self.model = model
        self.fast = np.asarray(fast, dtype=np.int64)
        self.fe = ForceEvaluator(model)
        self.ta = TangentAssembler(model, dofs=self.fast)
        EA = model.elements.EA
        self.tol = strain_tol * float(np.max(EA)) if EA is not None else strain_tol
        self.near = 1e-6 * (float(np.max(EA)) if EA is not None else 1.0)
        self.max_iter = int(max_iter)
        self.dense = len(self.fast) <= self.DENSE_MAX
        self.iterations = 0  # Newton updates of the last call (largest over members)
        self._lus: list = []  # sparse path: last factor of K_FF per member

    def rebind(self, model) -> None:
        """Solve from now on for ``model`` under another imposed strain
        (:meth:`femld.model.Model.at_strain`)."""
        self.model = model
        self.fe.rebind(model)
        self.ta.rebind(model)

    def _directions(self, q, rF, todo, err, prev, Kinv):
        """Newton directions ``K_FF^-1 r_F`` of the members ``todo`` (reusing tangents)."""
        if not self.dense:
            # factorisations are kept across calls: an integrator's successive states are
            # close, so the last factor usually still contracts the residual tenfold
            if len(self._lus) != len(q):
                self._lus = [None] * len(q)
            fresh = todo[~(err[todo] <= 0.1 * prev[todo])]
            fresh = np.union1d(fresh, [b for b in todo if self._lus[b] is None]).astype(int)
            if fresh.size:
                for b, K in zip(fresh, self.ta.sparse(q[fresh]), strict=True):
                    self._lus[b] = sparse_lu(K)
            return np.stack([self._lus[b].solve(rF[b]) for b in todo])
        if Kinv is None:  # too many members to keep their inverses: a fresh tangent each time
            return np.linalg.solve(self.ta.dense(q[todo]), rF[todo][..., None])[..., 0]
        fresh = todo[~(err[todo] <= 0.1 * prev[todo])]
        if fresh.size:
            Kinv[fresh] = np.linalg.inv(self.ta.dense(q[fresh]))
        return (Kinv[todo] @ rF[todo][..., None])[..., 0]

    def _descent(self, q, rF, members):
        """Directions ``(K_FF + mu I)^-1 r_F`` with ``mu`` making the matrix positive definite,
        for members whose Newton direction is not a descent direction of the energy."""
        K = (
            self.ta.dense(q[members])
            if self.dense
            else np.stack([Kb.toarray() for Kb in self.ta.sparse(q[members])])
        )
        w, V = np.linalg.eigh(K)
        mu = np.maximum(0.0, -w[:, :1]) + 1e-3 * np.abs(w).max(axis=1, keepdims=True)
        Vr = np.einsum("bji,bj->bi", V, rF[members])
        return np.einsum("bij,bj->bi", V, Vr / (w + mu))

    def solve(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Equilibrated states (B, n_red) and their residuals ``r(q)`` (B, n_red).

        ``q`` is not modified; its fast entries are the Newton start.
        """
        q = np.array(q, dtype=float, ndmin=2)
        F = self.fast
        r = self.fe.residual(q)
        E = None  # energies of q, evaluated only when a line search needs them
        keep = self.dense and len(q) * len(F) ** 2 <= self.KEEP_MAX
        Kinv = np.empty((len(q), len(F), len(F))) if keep else None
        # previous error; zero forces a fresh tangent at first (the sparse path starts from
        # its kept factors and refreshes those that do not contract)
        prev = np.zeros(len(q)) if self.dense else np.full(len(q), np.inf)
        tol = None
        for it in range(self.max_iter + 1):
            rF = r[:, F]
            err = np.abs(rF).max(axis=1) if len(F) else np.zeros(len(q))
            if tol is None:
                # rounding floor: forces ~1e16 times the starting residual cannot be resolved
                # (only reached from absurd states; an integrator's start is close)
                tol = np.maximum(self.tol, 1e-13 * np.where(np.isfinite(err), err, 0.0))
            todo = np.flatnonzero(np.isfinite(err) & (err > tol))
            if todo.size == 0:
                self.iterations = it
                return q, r
            if it == self.max_iter:
                # a stall within a few hundred times the tolerance is the rounding floor of the
                # co-rotational chord arithmetic (strain ~1e-10 at EA L/kT = 1e7), not a failure
                if np.all(err[todo] <= 1e3 * tol[todo]):
                    self.iterations = it
                    return q, r

                raise ConvergenceError(
                    f"fast-DOF equilibrium: Newton did not converge in {self.max_iter} "
                    f"iterations (largest fast residual {err[todo].max():.3g}, tolerance "
                    f"{tol[todo].max():.3g}); the state may be far from axial equilibrium or "
                    "unstable"
                )
            da = self._directions(q, rF, todo, err, prev, Kinv)
            prev = err
            # r = -dE/dq: da descends the energy iff r . da > 0; else K_FF is indefinite there
            slope = np.einsum("bi,bi->b", rF[todo], da)
            bad = ~(slope > 0)
            if bad.any():
                da[bad] = self._descent(q, rF, todo[bad])
                slope[bad] = np.einsum("bi,bi->b", rF[todo[bad]], da[bad])
                prev[todo[bad]] = 0.0
            norm0 = np.linalg.norm(rF[todo], axis=1)
            alpha = np.ones(len(todo))
            while True:
                qt = q.copy()
                qt[np.ix_(todo, F)] += alpha[:, None] * da
                # the whole batch, not the rows in ``todo``: a member's residual must not
                # depend on which other members are still iterating (the rounding of batched
                # products can)
                rt = self.fe.residual(qt)
                norm_t = np.linalg.norm(rt[np.ix_(todo, F)], axis=1)
                # close to equilibrium (strain-sized residual below 1e-6) a tenfold smaller
                # residual is Newton's own convergence, accepted without the energy; otherwise
                # an Armijo decrease of the energy or, where the energy change drowns in
                # rounding, a smaller residual
                ok = (norm0 <= self.near) & (norm_t < 0.1 * norm0)
                Et = None
                if not ok.all():
                    if E is None:
                        E = total_energy(self.model, q)
                    Et = total_energy(self.model, qt)
                    flat = np.abs(Et[todo] - E[todo]) <= 1e-12 * np.abs(E[todo])
                    ok |= (Et[todo] <= E[todo] - 1e-4 * alpha * slope) | (flat & (norm_t < norm0))
                if ok.all() or alpha.min() < self.MIN_STEP:
                    break
                alpha[~ok] *= 0.5
                prev[todo[~ok]] = 0.0  # and a fresh tangent next time
            q, r, E = qt, rt, Et
        raise AssertionError("unreachable")


class TangentAssembler:
    r"""Batched reduced tangent stiffness ``K_t = P^T (sum_e K_e) P`` for ensemble states.

    The map ``vec(K_e) -> vec(K_t)`` is linear and fixed, so it is precomputed once as the
    sparse matrix ``Q`` (one column per element-matrix entry); a batch of tangents is then one
    sparse-dense product.  ``dense`` gives (B, n, n) arrays; :meth:`sparse` gives one CSR
    matrix per member with a shared sparsity pattern.  With ``dofs`` the assembler builds only
    the block ``K_t[dofs][:, dofs]`` (n = len(dofs)).
    """

    def __init__(self, model, dofs: np.ndarray | None = None):
        self.model = model
        G = model.element_gather.tocsr()
        if dofs is not None:  # only the block of these reduced DOFs (rows and columns)
            G = G[:, np.asarray(dofs, dtype=np.int64)].tocsr()
        n = G.shape[1]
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
        # rows of Q are the nonzeros of K_t only (flat keys row * n + col, made unique), so
        # the set-up memory is O(nnz), not O(n^2) as an (n*n)-row matrix would need
        keys = np.concatenate(rr)
        self.pattern, slot = np.unique(keys, return_inverse=True)  # flat (row, col), sorted
        self.Qp = sp.csr_matrix(
            (np.concatenate(vv), (slot.ravel(), np.concatenate(cc))),
            shape=(len(self.pattern), n_el * k * k),
        )
        self.n = n
        # the fixed CSC layout of the pattern (sorted by column, then row): a member's matrix
        # is its data permuted into it, with no COO -> CSC conversion (sort) per call
        r, c = np.divmod(self.pattern, n)
        self._csc_order = np.lexsort((r, c))
        self._csc_indices = r[self._csc_order]
        self._csc_indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=n))])
        self._shifted = None  # the layout of C + diag(w) K_t (shifted_sparse)
        self.fe = ForceEvaluator(model)
        # element DOF positions that reach the block: the element is asked for those columns
        # of its tangent alone (ElementBatch.tangent_stiffness_columns; a type may compute
        # only them)
        self.columns = None
        if dofs is not None:
            pos = np.unique(np.flatnonzero(np.diff(G.indptr) > 0) % k)
            if len(pos) < k:
                self.columns = pos

    def rebind(self, model) -> None:
        """Assemble from now on for ``model`` under another imposed strain
        (:meth:`femld.model.Model.at_strain`)."""
        self.model = model
        self.fe.rebind(model)

    def element_tangents(self, q: np.ndarray) -> np.ndarray:
        """Element tangents (B, n_el * k * k) at reduced states ``q`` (B, n)."""
        el, xe = self.model.elements, self.fe.element_dofs(q)
        if self.columns is not None:
            Ke = el.tangent_stiffness_columns(xe, self.columns)
        else:
            Ke = el.tangent_stiffness(xe)
        return Ke.reshape(q.shape[0], -1)

    def dense(self, q: np.ndarray) -> np.ndarray:
        """Tangents (B, n, n)."""
        return self.assemble_dense(self.element_tangents(q))

    def assemble_dense(self, Ke: np.ndarray) -> np.ndarray:
        """Reduced matrices (B, n, n) of element matrices ``Ke`` (B, n_el, k, k) or (B, n_el k
        k) (any per-element matrices in the global element DOFs, e.g. a part of the tangent)."""
        B = Ke.shape[0]
        data = (self.Qp @ Ke.reshape(B, -1).T).T  # (B, nnz)
        out = np.zeros((B, self.n * self.n))
        out[:, self.pattern] = data
        return out.reshape(-1, self.n, self.n)

    def sparse(self, q: np.ndarray) -> list[sp.csc_matrix]:
        """One CSC tangent per member."""
        return self.assemble_sparse(self.element_tangents(q))

    def assemble_sparse(self, Ke: np.ndarray) -> list[sp.csc_matrix]:
        """One CSC reduced matrix per member of element matrices ``Ke`` (B, n_el, k, k), in
        the fixed layout of the pattern (the same matrices a COO -> CSC conversion gives)."""
        data = (self.Qp @ Ke.reshape(Ke.shape[0], -1).T).T
        shape, ind, ptr = (self.n, self.n), self._csc_indices, self._csc_indptr
        return [sp.csc_matrix((d[self._csc_order], ind, ptr), shape=shape) for d in data]

    def shifted_sparse(
        self, q: np.ndarray, C: sp.spmatrix, w: np.ndarray, shift: np.ndarray | None = None
    ) -> list[sp.csc_matrix]:
        """``C + diag(w) (K_t(q_b) + shift_b I)`` per member (CSC), the implicit step's
        matrices (``shift`` (B,), default none: the Newton step's regularisation), scattered into
        one fixed layout (the union of the patterns of ``C``, ``K_t`` and the diagonal, set up
        at the first call): the same values, entry by entry, as the sparse expression
        ``C + sp.diags(w) @ (K_t + shift_b I)`` (the same products and sums per entry), without
        its merges per call."""
        if self._shifted is None or self._shifted[0] is not C:
            self._shifted = (C, *self._shift_layout(sp.csc_matrix(C)))
        _, pos_c, data_c, pos_k, row_k, diag_k, pos_d, row_d, ind, ptr = self._shifted
        data = (self.Qp @ self.element_tangents(q).reshape(q.shape[0], -1).T).T
        out = []
        for b, d in enumerate(data):
            s = 0.0 if shift is None else float(shift[b])
            if s > 0:
                d = d.copy()
                d[diag_k] += s  # K_t + s I where K_t has the diagonal entry
            vals = np.zeros(len(ind))
            vals[pos_c] = data_c
            vals[pos_k] += w[row_k] * d
            if s > 0:
                vals[pos_d] += w[row_d] * s  # and where it has none
            out.append(sp.csc_matrix((vals, ind, ptr), shape=(self.n, self.n)))
        return out

    def _shift_layout(self, C: sp.csc_matrix):
        """Positions of ``C``'s and ``K_t``'s entries, and of the diagonal entries ``K_t``
        lacks, in the CSC layout of their union."""
        n = self.n
        C = C.copy()
        C.sum_duplicates()
        Cc = C.tocoo()
        keys_c = Cc.col.astype(np.int64) * n + Cc.row  # column-major flat keys
        r, c = np.divmod(self.pattern, n)
        keys_k = c * n + r
        keys_d = np.arange(n, dtype=np.int64) * (n + 1)  # the same in either order
        has_d = np.isin(keys_d, self.pattern)
        union = np.union1d(np.union1d(keys_c, keys_k), keys_d)
        pos_c = np.searchsorted(union, keys_c)
        pos_k = np.searchsorted(union, keys_k)
        diag_k = np.searchsorted(self.pattern, keys_d[has_d])  # into K_t's data
        row_d = np.flatnonzero(~has_d)
        pos_d = np.searchsorted(union, keys_d[~has_d])
        uc, ur = np.divmod(union, n)
        ptr = np.concatenate([[0], np.cumsum(np.bincount(uc, minlength=n))])
        return pos_c, Cc.data.copy(), pos_k, r, diag_k, pos_d, row_d, ur, ptr
