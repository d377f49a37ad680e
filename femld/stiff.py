r"""Stretching coordinates: the stiff shells of an extensible model.

A filament with a large stretching rigidity (``EA L / kT`` of 1e7 to 1e9 for real actin) holds its
contour length to within :math:`\sigma = (kT / EA L)^{1/2}` of its rest length, while its bending
fluctuations store a length :math:`\sim L^2 / \ell_p` in its shape.  Its Boltzmann distribution
lives in a thin shell around a curved manifold, and a step that moves along the tangent plane of
that manifold leaves the shell by the curvature of the step, :math:`O(|\Delta q|^2)`.  This module
names the shells, so that the exact sampler can put its proposals back onto them
(:class:`femld.integrators.metropolis.Metropolis`, ``proposal: projected``).

Coordinates
-----------
Elements are grouped by the drag-free DOFs (``xi_axial = 0``) that join them: the axial DOFs of a
segment's interior nodes are held at equilibrium, so a segment between two slow nodes (crosslinks,
supports, free ends) carries one uniform tension and has one stiff direction, not one per element.
Elements joined by identical DOFs (two filaments sharing both end nodes) form one group too, their
strains being the same function.  Group :math:`j` has the coordinate and stiffness

.. math:: c_j(q) = \sum_{e \in j} w_{je}\, \varepsilon_e(q), \quad
          w_{je} = \frac{l_{0e}}{L_j}, \qquad k_j = \sum_{e \in j} EA_e\, l_{0e}, \qquad
          \sigma_j = (kT / k_j)^{1/2},

(:math:`\varepsilon_e` the element-averaged membrane strain, :math:`L_j = \sum l_{0e}`), so that
the stretching energy of a uniformly strained group is :math:`k_j c_j^2 / 2`.  In the fixed frame
the interior axial DOFs cancel from :math:`c_j` exactly (:math:`\sum_e l_{0e}\varepsilon_e` is the
end-to-end axial change plus the stored length); in the co-rotational frame to second order in the
element rotations.  A group whose coordinate moves with a drag-free DOF at its boundary (a segment
ending in a node whose only other stiffness along the filament is its own: the tension there is
released by the fast equilibrium) is not a stiff direction of the slow DOFs and is dropped.

On the slow DOFs :math:`s` (drag-free DOFs :math:`a` at :math:`a^*(s)`) the gradient is the total
derivative :math:`\partial c/\partial s - (\partial c/\partial a) X`, :math:`X = K_{aa}^{-1}K_{as}`.

Units: the coordinates are strains (dimensionless), their gradients 1 / length on translations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

__all__ = ["StretchCoordinates", "stretch_coordinates", "RELEASED_FRACTION"]

#: a group whose reference gradient has more than this fraction of ``1 / L_j`` (the entry of an
#: unbalanced axial end) on a drag-free DOF is released by the fast equilibrium (interior
#: drag-free DOFs cancel exactly in the fixed frame, to the kink angles of a curved filament
#: otherwise)
RELEASED_FRACTION = 0.25


@dataclass
class StretchCoordinates:
    """The stiff stretching coordinates of a model (see the module docstring).

    Attributes
    ----------
    groups : list of ndarray of int
        The elements of each coordinate.
    weights : scipy.sparse.csr_matrix (m, n_el)
        ``w_je = l0_e / L_j``: ``c = eps @ weights.T``.
    stiffness : ndarray (m,)
        ``k_j = sum EA_e l0_e`` [force x length].
    element_mask : ndarray (n_el,) of bool
        Elements that belong to a coordinate.
    anchored : ndarray (m,) of bool
        Coordinates that no slow DOF changes at first order at the reference state (a segment
        whose ends are held, e.g. a filament between two supports): they change through the
        stored length of their bending alone, ``c_j - c_ref_j >= 0`` in the fixed frame.
    c_ref : ndarray (m,)
        The coordinates at the reference state (``q = 0``).
    slow, fast : ndarray of int
        Reduced indices of the slow and drag-free DOFs the gradients are condensed onto.
    """

    model: object
    groups: list
    weights: sp.csr_matrix
    stiffness: np.ndarray
    element_mask: np.ndarray
    slow: np.ndarray
    fast: np.ndarray
    anchored: np.ndarray | None = None
    c_ref: np.ndarray | None = None

    def __post_init__(self) -> None:
        from .assembly import ForceEvaluator

        el = self.model.elements
        k = 2 * self.model.node_dofs
        self._fe = ForceEvaluator(self.model)
        # one sparse map from the stacked element strain gradients (n_el k) to the coordinate
        # gradients on the slow and on the drag-free DOFs: entry ((e, i), (j, col)) is
        # w_je G[e k + i, col] (G the element gather), so a batch is one sparse product
        W = self.weights.tocsc()
        group = np.full(el.n_el, -1, np.int64)
        wgt = np.zeros(el.n_el)
        for e in range(el.n_el):
            lo, hi = W.indptr[e], W.indptr[e + 1]
            if hi > lo:
                group[e], wgt[e] = W.indices[lo], W.data[lo]
        G = self.model.element_gather.tocoo()
        e_of = G.row // k
        keep = group[e_of] >= 0
        r, col, v = G.row[keep], G.col[keep], G.data[keep] * wgt[e_of[keep]]
        j = group[e_of[keep]]
        nk = el.n_el * k

        def scatter(cols: np.ndarray) -> sp.csc_matrix:
            where = -np.ones(self.model.n_red, np.int64)
            where[cols] = np.arange(len(cols))
            sel = where[col] >= 0
            return sp.csr_matrix(
                (v[sel], (r[sel], j[sel] * len(cols) + where[col[sel]])),
                shape=(nk, self.m * len(cols)),
            ).T.tocsr()

        self._Qs = scatter(self.slow)
        self._Qf = scatter(self.fast) if len(self.fast) else None
        self._Qall = scatter(np.arange(self.model.n_red))

    @property
    def m(self) -> int:
        """Number of coordinates."""
        return len(self.groups)

    def sigma(self, kT: float) -> np.ndarray:
        """Thermal widths ``(kT / k_j)^{1/2}`` of the shells (m,) [strain]."""
        return np.sqrt(float(kT) / self.stiffness)

    def element_dofs(self, q: np.ndarray) -> np.ndarray:
        """Element DOFs (B, n_el, 2 nd) of reduced states ``q`` (B, n_red)."""
        return self._fe.element_dofs(q)

    def values(self, xe: np.ndarray) -> np.ndarray:
        """``c_j`` (B, m) from element DOFs ``xe`` (B, n_el, 2 nd)."""
        eps = self.model.elements.axial_strain(xe)
        return np.asarray(self.weights @ eps.T).T

    def _scatter(self, Q: sp.csr_matrix, xe: np.ndarray, n: int) -> np.ndarray:
        g = self.model.elements.axial_strain_gradient(xe).reshape(xe.shape[0], -1)
        return np.asarray(Q @ g.T).T.reshape(xe.shape[0], self.m, n)

    def gradients(self, xe: np.ndarray) -> np.ndarray:
        """``dc_j/dq`` (B, m, n_red) on all reduced DOFs (the drag-free ones held fixed)."""
        return self._scatter(self._Qall, xe, self.model.n_red)

    def slow_gradients(self, xe: np.ndarray, X: np.ndarray | None) -> np.ndarray:
        """Total derivative on the slow DOFs (B, m, n_s), the drag-free DOFs following their
        equilibrium: ``G_s - G_a X`` with ``X = K_aa^-1 K_as`` (B, n_a, n_s), or ``G_s`` when
        ``X`` is None (no drag-free DOFs)."""
        g = self.model.elements.axial_strain_gradient(xe).reshape(xe.shape[0], -1)
        B = xe.shape[0]
        Gs = np.asarray(self._Qs @ g.T).T.reshape(B, self.m, len(self.slow))
        if X is not None and self._Qf is not None:
            Gf = np.asarray(self._Qf @ g.T).T.reshape(B, self.m, len(self.fast))
            Gs = Gs - Gf @ X
        return np.ascontiguousarray(Gs)


def _groups(model, fast: np.ndarray) -> tuple[np.ndarray, int]:
    """Group label of every element: joined through drag-free DOFs its strain depends on, or
    through identical DOFs and geometry."""
    el = model.elements
    n_el, k = el.n_el, 2 * model.node_dofs
    G = model.element_gather.tocsr()
    from .assembly import ForceEvaluator

    xe0 = ForceEvaluator(model).element_dofs(np.zeros((1, model.n_red)))[0]
    g0 = el.axial_strain_gradient(xe0).reshape(-1)  # (n_el k,)
    # element-to-reduced-DOF incidence of the strain at the reference
    inc = sp.diags(g0) @ G  # (n_el k, n)
    rows = np.repeat(np.arange(n_el), k)
    E = sp.csr_matrix((np.ones(n_el * k), (rows, np.arange(n_el * k))), shape=(n_el, n_el * k))
    S = abs(E @ inc).tocsc()  # (n_el, n): |dEps_e / dq_j|
    scale = float(S.max()) if S.nnz else 1.0
    Sf = S[:, fast] if len(fast) else sp.csc_matrix((n_el, 0))
    Sf = (Sf > 1e-12 * scale).astype(float)
    adj = (Sf @ Sf.T).tocsr()
    # identical elements (two filaments sharing both end nodes along the same chord)
    touched = (abs(E @ G) > 0).tocsr()
    key: dict = {}
    dup_r, dup_c = [], []
    for e in range(n_el):
        cols = tuple(touched.indices[touched.indptr[e] : touched.indptr[e + 1]])
        geo = tuple(np.round(np.sort(np.r_[el.X1[e], el.X2[e]]), 12))
        kk = (cols, geo)
        if kk in key:
            dup_r.append(e)
            dup_c.append(key[kk])
        else:
            key[kk] = e
    if dup_r:
        adj = adj + sp.csr_matrix((np.ones(len(dup_r)), (dup_r, dup_c)), shape=(n_el, n_el))
    adj = adj + sp.eye(n_el, format="csr")
    n, lab = csgraph.connected_components(adj, directed=False)
    return lab, n


def stretch_coordinates(model, slow: np.ndarray, fast: np.ndarray) -> StretchCoordinates | None:
    """The stretching coordinates of ``model`` on the slow DOFs ``slow`` (drag-free ``fast``),
    or None where the element type has none (no ``EA``, ``membrane: full``, a plugin type
    without :meth:`~femld.elements.base.ElementBatch.axial_strain_gradient`) or no group is a
    stiff direction of the slow DOFs."""
    el = model.elements
    if model.linear or not el.stretch_coordinates:
        return None
    fast = np.asarray(fast, dtype=np.int64)
    slow = np.asarray(slow, dtype=np.int64)
    lab, n = _groups(model, fast)
    l0 = el.length
    L = np.bincount(lab, weights=l0, minlength=n)
    W = sp.csr_matrix((l0 / L[lab], (lab, np.arange(el.n_el))), shape=(n, el.n_el))
    sc = StretchCoordinates(
        model=model,
        groups=[np.flatnonzero(lab == j) for j in range(n)],
        weights=W,
        stiffness=np.bincount(lab, weights=el.EA * l0, minlength=n),
        element_mask=np.ones(el.n_el, bool),
        slow=slow,
        fast=fast,
    )
    # keep the groups that touch a free DOF and whose tension is not released by a drag-free
    # DOF at their boundary (there the reference gradient has a component that does not cancel)
    xe0 = sc.element_dofs(np.zeros((1, model.n_red)))
    G0 = np.abs(sc.gradients(xe0)[0])  # (n_groups, n)
    released = np.zeros(n, bool)
    if len(fast):
        # an unbalanced axial end contributes w_je / l0_e = 1 / L_j to the gradient
        released = G0[:, fast].max(axis=1) > RELEASED_FRACTION / L
    keep = np.flatnonzero(_has_free_dofs(model, lab, n) & ~released)
    if keep.size == 0:
        return None
    mask = np.isin(lab, keep)
    remap = -np.ones(n, np.int64)
    remap[keep] = np.arange(keep.size)
    sel = np.flatnonzero(mask)
    W = sp.csr_matrix((l0[sel] / L[lab[sel]], (remap[lab[sel]], sel)), shape=(keep.size, el.n_el))
    out = StretchCoordinates(
        model=model,
        groups=[sc.groups[j] for j in keep],
        weights=W,
        stiffness=sc.stiffness[keep],
        element_mask=mask,
        slow=slow,
        fast=fast,
    )
    xr = out.element_dofs(np.zeros((1, model.n_red)))
    out.anchored = np.abs(out.gradients(xr)[0][:, slow]).max(axis=1) <= 1e-9 / L[keep]
    out.c_ref = out.values(xr)[0]
    return out


def _has_free_dofs(model, lab: np.ndarray, n: int) -> np.ndarray:
    """Whether each group touches a free DOF at all (a group between supports does not)."""
    k = 2 * model.node_dofs
    G = model.element_gather.tocsr()
    per_el = np.asarray(abs(G).sum(axis=1)).ravel().reshape(-1, k).sum(axis=1) > 0
    return np.bincount(lab, weights=per_el.astype(float), minlength=n) > 0


def bending_tangents(model, sc: StretchCoordinates, q: np.ndarray) -> list[sp.csc_matrix]:
    """Reduced tangents (sparse, one per member of ``q``) without the stretching energy of the
    shells' elements (``EA l0 (grad eps grad eps^T + eps d2eps)`` removed): the metric in which
    :func:`project_onto_shells` finds the nearest point on the shells."""
    from .assembly import TangentAssembler

    ta = TangentAssembler(model)
    xe = sc.element_dofs(q)
    k = xe.shape[2]
    el = model.elements
    Ke = ta.element_tangents(q).reshape(xe.shape[:2] + (k, k))
    g = el.axial_strain_gradient(xe)
    EAl0 = (el.EA * el.length)[None, :, None, None]
    stretch = el.axial_geometric_stiffness(xe) + EAl0 * (g[..., :, None] * g[..., None, :])
    return ta.assemble_sparse(Ke - stretch * sc.element_mask[None, :, None, None])


def project_onto_shells(
    model,
    sc: StretchCoordinates,
    q: np.ndarray,
    target: np.ndarray,
    q0: np.ndarray,
    max_iter: int = 60,
    tol: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    r"""States on the shells ``c(q') = target`` (B, m) near the states ``q`` (B, n_red).

    Gauss-Newton on the nearest point in the metric ``H`` of the tangent at ``q0`` without the
    shells' stretching (:func:`bending_tangents`, the cheapest change of the elastic energy):
    each iterate moves the slow DOFs along ``W = H^-1 Gs(q')^T`` with the gradients of the
    current iterate, so a shell far below a draw (a stored length many times its width) is
    reached by shrinking every mode, not only those the start's gradient points along; a member
    whose step does not reduce its misfit has the step halved.  The drag-free DOFs are
    re-equilibrated at every iterate, all members at once.  Returns the states and whether each
    member reached the shells to ``tol`` of their thermal widths; a member that did not ends at
    its best iterate, which a sampler's burn-in relaxes.  Used by
    :func:`femld.start.equilibrium_start`; the sampler's own projection, which needs an explicit
    inverse, is :meth:`femld.integrators.metropolis.Metropolis._project`."""
    from .assembly import FastEquilibrium
    from .errors import ConvergenceError
    from .linalg import sparse_lu

    S, F = sc.slow, sc.fast
    w = sc.sigma(float(model.bath.kT))
    q = np.array(q, float, ndmin=2)
    B = len(q)
    K = bending_tangents(model, sc, np.asarray(q0, float)[None])[0].tocsr()[S][:, S].tocsc()
    try:  # a small shift keeps free rigid motions (periodic cells) and mechanisms solvable
        lu = sparse_lu((K + 1e-6 * float(np.abs(K.diagonal()).max()) * sp.eye(len(S))).tocsc())
    except RuntimeError:
        return q, np.zeros(B, bool)
    fast_eq = FastEquilibrium(model, F) if len(F) else None

    def misfit(qt):
        good = np.all(np.isfinite(qt), axis=1)
        if fast_eq is not None:
            try:
                qt = fast_eq.solve(qt)[0]
            except ConvergenceError:
                return qt, np.full((len(qt), sc.m), np.inf)
        R = sc.values(sc.element_dofs(qt)) - target
        return qt, np.where((good & np.all(np.isfinite(R), axis=1))[:, None], R, np.inf)

    qt, R = misfit(q.copy())
    out = np.where(np.isfinite(R).all(axis=1)[:, None], qt, q)
    conv = np.zeros(B, bool)
    for _ in range(max_iter):
        norm = np.linalg.norm(R / w, axis=1)
        conv = np.all(np.abs(R) <= tol * w, axis=1)
        todo = np.flatnonzero(np.isfinite(norm) & ~conv)
        if todo.size == 0:
            break
        Gs = sc.slow_gradients(sc.element_dofs(qt[todo]), None)  # (b, m, n_s)
        step = np.zeros((B, len(S)))
        for i, b in enumerate(todo):
            Ws = lu.solve(np.ascontiguousarray(Gs[i].T))  # (n_s, m)
            try:
                step[b] = Ws @ np.linalg.solve(Gs[i] @ Ws, R[b])
            except np.linalg.LinAlgError:
                norm[b] = np.inf
        alpha = np.ones(B)
        moved = np.zeros(B, bool)
        for _ in range(20):
            trial = np.flatnonzero(np.isfinite(norm) & ~conv & ~moved & (alpha > 2.0**-20))
            if trial.size == 0:
                break
            qn = qt.copy()
            qn[np.ix_(trial, S)] -= alpha[trial, None] * step[trial]
            qn, Rn = misfit(qn)
            better = np.linalg.norm(Rn / w, axis=1) < norm
            take = trial[better[trial]]
            qt[take], R[take] = qn[take], Rn[take]
            moved[take] = True
            alpha[trial[~better[trial]]] *= 0.5
        stuck = np.isfinite(norm) & ~conv & ~moved
        if stuck.all() or not moved.any():
            break
    out = np.where(np.isfinite(R).all(axis=1)[:, None], qt, q)
    return out, np.all(np.abs(R) <= tol * w, axis=1)
