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
    return StretchCoordinates(
        model=model,
        groups=[sc.groups[j] for j in keep],
        weights=W,
        stiffness=sc.stiffness[keep],
        element_mask=mask,
        slow=slow,
        fast=fast,
    )


def _has_free_dofs(model, lab: np.ndarray, n: int) -> np.ndarray:
    """Whether each group touches a free DOF at all (a group between supports does not)."""
    k = 2 * model.node_dofs
    G = model.element_gather.tocsr()
    per_el = np.asarray(abs(G).sum(axis=1)).ravel().reshape(-1, k).sum(axis=1) > 0
    return np.bincount(lab, weights=per_el.astype(float), minlength=n) > 0
