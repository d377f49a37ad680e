"""Drawing of filament networks and their boundary conditions (matplotlib, imported lazily).

:func:`draw_network` draws from the spec geometry (polyline vertices and element counts), so a
network without supports, which cannot be compiled, can be drawn too.  A displacement field
``x`` is indexed by the node numbering of the compiled :class:`~femld.model.Model`, which
:func:`node_layout` reproduces.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..model import mesh_nodes
from ..scene import ModelSpec

__all__ = ["draw_network", "node_layout"]


def node_layout(spec: ModelSpec) -> tuple[np.ndarray, list[np.ndarray]]:
    """Reference node coordinates and each filament's node indices after welding.

    The numbering follows :meth:`femld.model.Model.from_spec`.  Filaments are meshed in order,
    and welded nodes are merged into the lowest-numbered node of their group, keeping the
    order.  Displacements taken from a compiled model (``model.full(q)``) can thus be drawn
    without compiling.

    Returns
    -------
    X : ndarray (n_nodes, dimension)
        Node coordinates [length].
    nodes : list of ndarray
        Global node indices along every filament, in ``spec.filaments`` order.
    """
    coords, local = [], []
    offset = 0
    for fil in spec.filaments:
        Xf = mesh_nodes(fil)
        coords.append(Xf)
        local.append(np.arange(offset, offset + len(Xf)))
        offset += len(Xf)
    X = np.concatenate(coords)
    by_id = {f.id: k for k, f in enumerate(spec.filaments)}
    rows, cols = [], []
    for c in spec.crosslinks:
        ids = [int(local[by_id[f]][_index(at, len(local[by_id[f]]))]) for f, at in c.nodes]
        rows += ids[1:]
        cols += ids[:-1]
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(X)
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    first = np.full(lab.max() + 1, n)
    np.minimum.at(first, lab, np.arange(n))
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    new = rank[lab]
    keep = np.sort(first)
    return X[keep], [new[v] for v in local]


def draw_network(
    spec: Any,
    ax=None,
    x: np.ndarray | None = None,
    *,
    scale: float = 1.0,
    show_crosslinks: bool = True,
    show_supports: bool = True,
    show_reference: bool | None = None,
    color: Any = "C0",
    linewidth: float = 1.0,
    crosslink_size: float = 6.0,
    box: tuple[float, ...] | None = None,
):
    """Draw a network (optionally deformed) with its crosslinks and boundary conditions.

    Parameters
    ----------
    spec : ModelSpec or Model
        The network.  A compiled :class:`~femld.model.Model` gives its own node coordinates.
    ax : matplotlib Axes, optional
        Where to draw; default a new figure.
    x : ndarray, optional
        Node displacements [length], shape ``(n_nodes, k >= 2)`` in the compiled model's node
        numbering (e.g. ``model.full(q).reshape(-1, model.node_dofs)``), or the flat full DOF
        vector.  Only the first two components are used: the x-y projection is drawn.
    scale : float
        Magnification of ``x`` for drawing.
    show_crosslinks : bool
        Mark the welded nodes with dots.
    show_supports : bool
        Draw the boundary conditions.  With ``spec.shear``, the bottom clamps are drawn as a
        hatched wall and the top plate as a thick bar with an arrow in the shear direction
        (the sign of ``gamma``).  Explicit supports are drawn as markers: clamp (square),
        hinge (triangle), prescribed (diamond).
    show_reference : bool, optional
        Also draw the undeformed network in light grey; default: when ``x`` is given.
    color, linewidth, crosslink_size
        Style of the filaments and crosslink dots.
    box : (W, H) or (x_min, y_min, x_max, y_max), optional
        The network's box [length].  When given, it is drawn as a dotted outline and the
        shear walls span its width; otherwise they span the nodes.

    Returns
    -------
    matplotlib.axes.Axes
    """
    if hasattr(spec, "spec") and hasattr(spec, "X"):  # a compiled Model
        model, spec = spec, spec.spec
        X = np.asarray(model.X, float)
        nodes = [np.asarray(m.nodes) for m in model.filaments]
    else:
        X, nodes = node_layout(spec)
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    from matplotlib.collections import LineCollection

    X2 = X[:, :2]
    disp = np.zeros_like(X2)
    if x is not None:
        xa = np.asarray(x, float)
        if xa.ndim == 1:
            if xa.size % len(X):
                raise ValueError(f"x has {xa.size} entries, not a multiple of the {len(X)} nodes")
            xa = xa.reshape(len(X), -1)
        if xa.shape[0] != len(X) or xa.shape[1] < 2:
            raise ValueError(
                f"x has shape {xa.shape}; need (n_nodes = {len(X)}, >= 2) displacements"
            )
        disp = scale * xa[:, :2]
    Y = X2 + disp
    bounds = None
    if box is not None:
        b = [float(v) for v in box]
        bounds = (0.0, 0.0, *b) if len(b) == 2 else tuple(b)
        from matplotlib.patches import Rectangle

        ax.add_patch(
            Rectangle(
                bounds[:2],
                bounds[2] - bounds[0],
                bounds[3] - bounds[1],
                fill=False,
                linestyle=":",
                edgecolor="0.5",
                zorder=0,
            )
        )
    if show_reference is None:
        show_reference = x is not None
    if show_reference:
        ax.add_collection(
            LineCollection([X2[v] for v in nodes], colors="0.8", linewidths=linewidth, zorder=1)
        )
    ax.add_collection(
        LineCollection([Y[v] for v in nodes], colors=color, linewidths=linewidth, zorder=2)
    )
    by_id = {f.id: k for k, f in enumerate(spec.filaments)}

    def gnode(fid, at) -> int:
        v = nodes[by_id[fid]]
        return int(v[_index(at, len(v))])

    if show_crosslinks and spec.crosslinks:
        xl = np.unique([gnode(*c.nodes[0]) for c in spec.crosslinks])
        ax.scatter(Y[xl, 0], Y[xl, 1], s=crosslink_size, c="k", zorder=3, linewidths=0)
    if show_supports:
        marker = {"clamp": "s", "hinge": "^", "prescribed": "D"}
        for s in spec.supports:
            k = gnode(s.filament, s.at)
            ax.plot(*Y[k], marker=marker[s.type], color="k", ms=5, mfc="w", zorder=4)
        if spec.shear is not None:
            _draw_shear(ax, spec.shear, X2, disp, bounds)
    ax.set_aspect("equal")
    ax.autoscale_view()
    return ax


def _draw_shear(ax, shear, X, disp, bounds) -> None:
    from matplotlib.patches import FancyArrowPatch, Rectangle

    bottom = X[:, 1].min() if shear.bottom is None else shear.bottom
    top = X[:, 1].max() if shear.top is None else shear.top
    H = top - bottom
    x0, x1 = (X[:, 0].min(), X[:, 0].max()) if bounds is None else (bounds[0], bounds[2])
    W = x1 - x0
    pad, t = 0.04 * W, 0.05 * H
    on_top = np.abs(X[:, 1] - top) <= shear.tolerance * H
    # the plate moves with its nodes; in the reference drawing it sits at rest
    shift = float(disp[on_top, 0].mean()) if np.any(on_top) else 0.0
    ax.add_patch(
        Rectangle(
            (x0 - pad, bottom - t),
            W + 2 * pad,
            t,
            hatch="////",
            fill=False,
            edgecolor="0.35",
            linewidth=0,
            zorder=0,
        )
    )
    ax.plot([x0 - pad, x1 + pad], [bottom, bottom], color="k", lw=1.5, zorder=0)
    ax.add_patch(
        Rectangle(
            (x0 - pad + shift, top), W + 2 * pad, t, facecolor="0.45", edgecolor="k", zorder=0
        )
    )
    sign = -1.0 if shear.gamma < 0 else 1.0
    xa = x1 + pad + shift + 0.02 * W if sign > 0 else x0 - pad + shift - 0.02 * W
    ax.add_patch(
        FancyArrowPatch(
            (xa, top + t / 2),
            (xa + sign * 0.15 * W, top + t / 2),
            arrowstyle="-|>",
            mutation_scale=12,
            color="k",
            lw=1.5,
        )
    )
    ax.text(xa + sign * 0.075 * W, top + 1.6 * t, r"$\gamma$", ha="center", va="bottom")


def _index(at, n: int) -> int:
    return 0 if at == "start" else n - 1 if at == "end" else int(at)
