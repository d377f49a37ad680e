"""Zero-energy motions of a compiled model: free rigid-body modes, the floppy mechanisms
that spring crosslinks leave, and the shear protocol's load-path check.

The functions take a :class:`~femld.model.Model` (read only).  ``femld validate`` prints
:func:`mechanism_lines`; ``Model.from_spec`` calls :func:`check_load_path` (shear scenes) and
:func:`check_constrained` (every model whose rigid motions are not left to the drag).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csg
import scipy.sparse.linalg as spla

from .compile import assemble, null_space
from .errors import ModelError
from .linalg import sparse_lu

__all__ = [
    "components",
    "free_rigid_modes",
    "floppy_modes",
    "check_constrained",
    "check_load_path",
    "mechanism_lines",
]


def check_load_path(model) -> None:
    sh = model.shear
    bottom, top = set(sh.bottom.tolist()), set(sh.top.tolist())
    loose = []
    spanning = 0
    for nodes in components(model):
        ns = set(nodes.tolist())
        b, t = bool(ns & bottom), bool(ns & top)
        if b and t:
            spanning += 1
        elif not (b or t):
            loose.append(sorted({model.filaments[model.dof_owner[n][0]].id for n in nodes}))
    if spanning == 0:
        raise ModelError(
            "model.shear: no load path: no chain of filaments and crosslinks connects the "
            f"bottom edge (y = {sh.y_bottom:g}) to the plate (y = "
            f"{sh.y_bottom + sh.height:g}); add filaments or crosslinks, or generate the "
            "network with more or longer filaments"
        )
    if loose:
        raise ModelError(
            "model.shear: filament cluster(s) "
            + "; ".join(", ".join(repr(f) for f in c) for c in loose[:5])
            + (" ..." if len(loose) > 5 else "")
            + " touch neither the bottom nor the plate and would float free; remove them "
            "(femld.networks.mikado(prune=True) does)"
        )


def components(model) -> list[np.ndarray]:
    """Node index arrays of the connected parts of the model (shared nodes connect)."""
    n = len(model.X)
    e = model.element_nodes
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    k, labels = csg.connected_components(g, directed=False)
    return [np.flatnonzero(labels == i) for i in range(k)]


def rigid_basis(
    model, nodes: np.ndarray, X: np.ndarray | None = None, rotations: bool = True
) -> tuple[sp.csc_matrix, np.ndarray]:
    """Full-DOF rigid motions of a node set (sparse, n_full x 3 in 2D, x 6 in 3D):
    translations, then (``rotations``) rotations about its centroid, with the nodes at
    ``X`` (default: the model's reference points)."""
    nd, dim = model.node_dofs, model.dimension
    Xf = model.X[nodes] if X is None else X
    c = Xf.mean(axis=0)
    rows, cols, vals = [], [], []
    for a in range(dim):
        rows.append(nodes * nd + a)
        vals.append(np.ones(len(nodes)))
        cols.append(np.full(len(nodes), a))
    rdofs = model.elements.rotation_dofs
    axes = ([2] if dim == 2 else [0, 1, 2]) if rotations else []
    for j, k in enumerate(axes):
        omega = np.zeros(3)
        omega[k] = 1.0
        r = np.zeros((len(nodes), 3))
        r[:, :dim] = Xf - c
        disp = np.cross(omega, r)[:, :dim]
        for a in range(dim):
            rows.append(nodes * nd + a)
            vals.append(disp[:, a])
            cols.append(np.full(len(nodes), dim + j))
        rows.append(nodes * nd + (rdofs[0] if dim == 2 else rdofs[k]))
        vals.append(np.ones(len(nodes)))
        cols.append(np.full(len(nodes), dim + j))
    R = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(model.n_full, dim + len(axes)),
    )
    return R, c


def free_rigid_modes(model) -> list[str]:
    """Names of the rigid-body motions that the supports leave free (empty when none).

    A rigid motion ``R c`` of a connected part is free when it lies in the span of the free
    DOFs (``(I - P P^T) R c = 0``; the columns of ``P`` are orthonormal) and costs no energy
    (``K P^T R c = 0``).
    """
    dim = model.dimension
    K = model.K
    kscale = max(abs(K).max(), 1e-300)
    names = []
    for nodes in components(model):
        R, c = rigid_basis(model, nodes)
        R = R.toarray()
        Rr = model.P.T @ R
        outside = R - model.P @ Rr
        A = np.vstack([outside, (K @ Rr) / kscale])
        Cb = null_space(A, 1e-8)
        if Cb.shape[1] == 0:
            continue
        owner = sorted({model.filaments[model.dof_owner[n][0]].id for n in nodes})
        who = ("filament " if len(owner) == 1 else "filaments ") + ", ".join(repr(o) for o in owner)
        # canonical basis: pure translations first, then rotations whose translation part
        # is orthogonal to them (so the pivot point is well defined)
        N1 = null_space(Cb[dim:, :], 1e-8)
        T = Cb @ N1
        N2 = null_space(N1.T, 1e-8) if N1.shape[1] else np.eye(Cb.shape[1])
        Rm = Cb @ N2
        if T.shape[1]:
            Qt, _ = np.linalg.qr(T[:dim])
            Rm[:dim] -= Qt @ (Qt.T @ Rm[:dim])
        for t in T.T:
            d = t[:dim] / np.linalg.norm(t[:dim])
            d = d * np.sign(d[np.argmax(np.abs(d))])
            names.append(f"{who}: translation along {_fmt(d)}")
        for coef in Rm.T:
            t, w = coef[:dim], coef[dim:]
            if dim == 2:
                p = c + np.array([-t[1], t[0]]) / w[0]
                names.append(f"{who}: rotation about point {_fmt(p)}")
            else:
                ax = w / np.linalg.norm(w)
                names.append(f"{who}: rotation about axis {_fmt(ax)}")
    return names


def bodies(model) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """The parts that spring crosslinks join: connected sets of filament elements (welded
    filaments share nodes), each as ``(nodes, X)`` with its nodes at continuous (unwrapped)
    positions, or ``X = None`` where the part closes through its own periodic images (it
    then cannot rotate rigidly at all, or only about its winding axis; only its
    translations are kept, so a mechanism there can be missed, never invented)."""
    n, dim, nd = len(model.X), model.dimension, model.node_dofs
    fil = np.setdiff1d(np.arange(model.n_elements), model.linker_elements)
    e = model.element_nodes[fil]
    # image shift of each element's second node relative to its first
    rel = model.X[e[:, 1]] - model.X[e[:, 0]]
    if model.element_offset is not None:
        off = model.element_offset[fil]
        rel = rel + off[:, nd : nd + dim] - off[:, :dim]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    k, labels = csg.connected_components(g, directed=False)
    # directed edge list both ways, so a breadth-first tree can place every node
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    vec = np.concatenate([rel, -rel])
    edge_of = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(src, dst, strict=True))}
    gs = sp.coo_matrix((np.ones(len(src)), (src, dst)), shape=(n, n)).tocsr()
    size = max(float(np.ptp(model.X, axis=0).max()), 1e-300)
    on_element = np.zeros(n, bool)
    on_element[e.ravel()] = True
    U = np.zeros((n, dim))  # each part writes only its own nodes, its root at 0
    out = []
    for i in range(k):
        nodes = np.flatnonzero(labels == i)
        if len(nodes) == 1 or not on_element[nodes].any():
            continue
        order, pred = csg.breadth_first_order(gs, int(nodes[0]), directed=True)
        U[order[0]] = 0.0
        for j in order[1:]:
            U[j] = U[pred[j]] + vec[edge_of[(int(pred[j]), int(j))]]
        mine = labels[e[:, 0]] == i
        closes = np.abs(U[e[mine, 1]] - U[e[mine, 0]] - rel[mine]).max() <= 1e-9 * size
        out.append((nodes, U[nodes] if closes else None))
    return out


def floppy_modes(model, tol: float = 1e-12, k_max: int = 24) -> tuple[int, bool, list[str]]:
    """Zero-energy mechanisms that the spring crosslinks leave, beyond the rigid motions.

    Beams have no mechanism of their own, so a zero-energy motion moves every welded part
    rigidly, ``x = R c`` (the part's rigid motions ``R``), and stretches no crosslink.  Its
    coefficients are the null space of ``M = O + R^T K_link R / s``: ``O = R^T (I - P P^T) R``
    is the part of the motion the supports (and a filament's missing twist DOF) forbid,
    ``K_link`` the stiffness of the spring crosslinks alone (the beams' part vanishes
    exactly on rigid motions, so it is left out: its rounding, ``eps EA / h``, would swamp a
    spring's ``k``), and ``s`` the largest diagonal entry of ``R^T K_link R``.  ``M`` is
    small (5-6 columns per welded part in 3D, 3 in 2D) and sparse, and the columns of ``R``
    have unit norm, so its eigenvalues are O(1) and those below ``tol`` are the mechanisms
    (rounding leaves them at ~1e-16; a freely hinged spring's neighbours, not a mechanism,
    sit at >= 1e-10 even for a linker bending stiffness 1e-3 of its axial one).

    Central springs (``k_bend = 0``) below the Maxwell count leave many (a sub-isostatic
    network, whose zero linear modulus is a result, not an error); ``k_bend > 0`` linkers
    still leave each filament held by one linker free to turn about the linker's axis.
    The rigid motions of whole connected parts are :meth:`free_rigid_modes`.  The count
    is that of the linear (reference) stiffness: the geometric stiffness of pre-stretched
    springs (``rest_length`` off the built distance) can stabilise a mechanism at first
    order, which this count does not see.

    Returns
    -------
    count : int
        Number of mechanisms: exact up to 1500 rigid-motion coefficients (a dense
        eigensolver), else the number among the ``k_max`` softest.
    exact : bool
        False when ``count`` is a lower bound (all ``k_max`` softest were mechanisms).
    names : list of str
        For up to three mechanisms, the filaments that move most in it.
    """
    if len(model.linker_elements) == 0:
        return 0, True, []
    blocks, owners = [], []
    for nodes, X in bodies(model):
        R, _ = rigid_basis(model, nodes, X, rotations=X is not None)
        norms = np.sqrt(np.asarray(R.multiply(R).sum(axis=0)).ravel())
        blocks.append((R @ sp.diags(1.0 / norms)).tocsc())
        owners.append(nodes)
    if not blocks:
        return 0, True, []
    R = sp.hstack(blocks).tocsc()
    Rr = (model.P.T @ R).tocsc()
    outside = (R - model.P @ Rr).tocsc()
    Ke = model.elements.bending_stiffness() + model.elements.axial_stiffness()
    link = model.linker_elements
    K_link = assemble(Ke[link], model.dofmap[link], model.n_full)
    Kb = (R.T @ (K_link @ R)).tocsc()
    s = float(np.abs(Kb.diagonal()).max())
    M = (outside.T @ outside + Kb / (s if s > 0 else 1.0)).tocsc()
    M = (0.5 * (M + M.T)).tocsc()
    m = M.shape[0]
    if m <= 1500:
        lam, V = np.linalg.eigh(M.toarray())
        exact = True
    else:
        # shift-invert about -1e-10: a mechanism maps to ~1e10, a stiff mode to <= 1/tol'
        shift = -1e-10
        lu = sparse_lu(M - shift * sp.identity(m, format="csc"))
        op = spla.LinearOperator((m, m), matvec=lu.solve, dtype=float)
        lam, V = spla.eigsh(M, k=min(k_max, m - 1), sigma=shift, OPinv=op, tol=1e-8)
        exact = bool(np.sum(lam < tol) < len(lam))
    null = np.flatnonzero(lam < tol)
    null = null[np.argsort(lam[null])]
    starts = np.concatenate([[0], np.cumsum([b.shape[1] for b in blocks])])
    names = []
    for j in null[:3]:
        v = V[:, j]
        w = np.array([np.linalg.norm(v[a:b]) for a, b in zip(starts[:-1], starts[1:], strict=True)])
        moving = np.flatnonzero(w > 0.1 * w.max())
        fils = sorted({model.filaments[model.dof_owner[owners[b][0]][0]].id for b in moving})
        more = f" and {len(fils) - 4} more" if len(fils) > 4 else ""
        names.append(", ".join(repr(f) for f in fils[:4]) + more)
    return len(null), exact, names


def check_constrained(model) -> None:
    """Raise :class:`ModelError` if the supports leave a rigid-body motion, or any single DOF,
    without stiffness.

    Beams have no zero-energy motion of their own: bending and stretching together resist
    every motion of a welded part except its rigid ones, and a rotation that no element
    resists (the twist of a beam without torsion) is not a DOF at all (``_node_bases``).  So
    the zero-energy motions of a model are the rigid motions of its parts, found here
    (:func:`free_rigid_modes`), and the mechanisms of its spring crosslinks, which are a
    result rather than an error (:func:`floppy_modes`).  A DOF with zero stiffness on the
    diagonal is the one case left, checked in O(n); no factorisation of ``K`` is needed.
    """
    named = free_rigid_modes(model)
    if named:
        raise ModelError(
            f"the model is under-constrained: {len(named)} free rigid-body mode(s) "
            f"({'; '.join(named)}). Add supports (hinge or clamp) that fix them."
        )
    diag = model.K.diagonal()
    loose = np.flatnonzero(~(diag > 0.0))
    if len(loose):
        raise ModelError(
            f"the stiffness matrix is singular although no rigid-body motion is free: "
            f"{len(loose)} DOF(s) carry no stiffness ({model.describe_dof(int(loose[0]))}"
            f"{' and more' if len(loose) > 1 else ''}), a zero-energy mechanism; add "
            "supports or crosslinks"
        )


def mechanism_lines(model) -> list[str]:
    if len(model.linker_elements) == 0:
        return []
    n, exact, names = floppy_modes(model)
    if n == 0:
        return ["mechanisms: none (the spring crosslinks leave no zero-energy motion)"]
    return [
        f"mechanisms: {'' if exact else 'at least '}{n} zero-energy (floppy) mode(s) left "
        "by the spring crosslinks, e.g. moving filaments "
        + "; ".join(f"[{f}]" for f in names)
        + " (their linear stiffness is zero: k_bend > 0 or more crosslinks remove them)"
    ]


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.where(np.abs(v) < 1e-12, 0.0, v)) + ")"
