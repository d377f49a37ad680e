"""Drawing of filament networks and their boundary conditions (matplotlib, imported lazily).

:func:`draw_network` draws from the spec geometry (polyline vertices and element counts), so a
network without supports, which cannot be compiled, can be drawn too.  A displacement field
``x`` is indexed by the node numbering of the compiled :class:`~femld.model.Model`, which
:func:`node_layout` reproduces.  A periodic network (``model.periodic``) is drawn with its cell
outline, its filaments unwrapped as the spec gives them, or wrapped into the cell
(``wrap=True``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..compile import mesh_nodes
from ..model import as_spec
from ..scene import ModelSpec
from .graph import components

__all__ = ["draw_network", "draw_network_3d", "node_layout"]


def node_layout(spec: ModelSpec) -> tuple[np.ndarray, list[np.ndarray]]:
    """Reference node coordinates and each filament's node indices after welding.

    The numbering follows :meth:`femld.model.Model.from_spec`.  Filaments are meshed in order,
    and rigidly welded nodes are merged into the lowest-numbered node of their group, keeping
    the order (spring crosslinks keep their two nodes).  Displacements taken from a compiled
    model (``model.full(q)``) can thus be drawn without compiling.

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
        if c.type != "rigid":  # a spring joins two nodes, it does not merge them
            continue
        ids = [int(local[by_id[f]][_index(at, len(local[by_id[f]]))]) for f, at in c.nodes]
        rows += ids[1:]
        cols += ids[:-1]
    n = len(X)
    lab = components(n, rows, cols)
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
    wrap: bool = False,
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
        shear walls span its width; otherwise they span the nodes.  Ignored for a periodic
        network, whose cell is drawn.
    wrap : bool
        Periodic networks only.  False (default): every filament is drawn unwrapped, as the
        spec gives it, so filaments reach past the cell, which is drawn as a dashed outline.
        True: every element is moved into the cell by lattice vectors (Lees--Edwards images
        across y shifted by ``gamma Ly`` along x when ``x`` is drawn) and the drawing is
        clipped to the cell, so that the cell shows one tile of the infinite network.

    Notes
    -----
    In a periodic cell the displacement of a node's image is the node's displacement plus the
    Lees--Edwards offset ``gamma n_y Ly e_x`` (``gamma = spec.periodic.gamma``, the strain of
    the model that gave ``x``); the drawing adds it (times ``scale``) to the unwrapped
    filaments.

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

    if spec.periodic is not None and len(spec.periodic.box) == 2:
        return _draw_periodic(
            spec,
            ax,
            X,
            nodes,
            x,
            scale=scale,
            show_crosslinks=show_crosslinks,
            show_supports=show_supports,
            show_reference=show_reference,
            color=color,
            linewidth=linewidth,
            crosslink_size=crosslink_size,
            wrap=wrap,
        )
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


def _displacements(x, n: int) -> np.ndarray | None:
    """``x`` as an (n, >= 2) array of node displacements, checked."""
    if x is None:
        return None
    xa = np.asarray(x, float)
    if xa.ndim == 1:
        if xa.size % n:
            raise ValueError(f"x has {xa.size} entries, not a multiple of the {n} nodes")
        xa = xa.reshape(n, -1)
    if xa.shape[0] != n or xa.shape[1] < 2:
        raise ValueError(f"x has shape {xa.shape}; need (n_nodes = {n}, >= 2) displacements")
    return xa


def _draw_periodic(
    spec,
    ax,
    X,
    nodes,
    x,
    *,
    scale,
    show_crosslinks,
    show_supports,
    show_reference,
    color,
    linewidth,
    crosslink_size,
    wrap,
):
    """:func:`draw_network` for a 2D periodic cell (unwrapped, or wrapped with ``wrap``)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    pc = spec.periodic
    L = np.asarray(pc.lengths, float)
    o = np.asarray(pc.origin_point, float)
    X2 = X[:, :2]
    xa = _displacements(x, len(X))
    le = 0.0 if xa is None else float(pc.gamma) * L[1] * scale  # drawn image offset
    ref, cur = [], []  # unwrapped node positions of every filament: reference, drawn
    for fil, v in zip(spec.filaments, nodes, strict=True):
        Xf = mesh_nodes(fil)[:, :2]
        ref.append(Xf)
        if xa is None:
            cur.append(Xf)
        else:  # an image sees its node's displacement plus the Lees-Edwards offset
            n_y = np.rint((Xf[:, 1] - X2[v, 1]) / L[1])
            cur.append(Xf + scale * xa[v, :2] + np.outer(n_y, [le, 0.0]))
    cell = Rectangle(o, L[0], L[1], fill=False, linestyle="--", edgecolor="0.4", zorder=0)
    ax.add_patch(cell)
    if show_reference is None:
        show_reference = x is not None
    by_id = {f.id: k for k, f in enumerate(spec.filaments)}
    # a dot at every welded vertex of every filament (the images of one junction included)
    xl = [(by_id[f], at) for c in spec.crosslinks for f, at in c.nodes]
    xl = [(k, _index(at, len(nodes[k]))) for k, at in xl]

    def layer(polys, offset, colors, z):
        if wrap:
            seg = np.concatenate([np.stack([p[:-1], p[1:]], axis=1) for p in polys])
            seg = seg - _cell_shift(seg.mean(axis=1), o, L, offset)[:, None, :]
            # elements are shorter than half the cell, so the neighbouring tiles cover it;
            # the Lees-Edwards offset of a row is reduced to within half a cell
            copies = []
            for j in (-1, 0, 1):
                base = j * offset - L[0] * np.rint(j * offset / L[0])
                copies += [seg + np.array([i * L[0] + base, j * L[1]]) for i in (-1, 0, 1)]
            lc = LineCollection(np.concatenate(copies), colors=colors, linewidths=linewidth)
            lc.set_clip_path(cell)
        else:
            lc = LineCollection(polys, colors=colors, linewidths=linewidth)
        lc.set_zorder(z)
        ax.add_collection(lc)

    if show_reference:
        layer(ref, 0.0, "0.8", 1)
    layer(cur, le, color, 2)
    if show_crosslinks and xl:
        pts = np.asarray([cur[k][j] for k, j in xl])
        if wrap:
            pts = pts - _cell_shift(pts, o, L, le)
        ax.scatter(pts[:, 0], pts[:, 1], s=crosslink_size, c="k", zorder=3, linewidths=0)
    if show_supports:
        marker = {"clamp": "s", "hinge": "^", "prescribed": "D"}
        for sup in spec.supports:
            k = by_id[sup.filament]
            p = cur[k][_index(sup.at, len(nodes[k]))]
            if wrap:
                p = p - _cell_shift(p[None], o, L, le)[0]
            ax.plot(*p, marker=marker[sup.type], color="k", ms=5, mfc="w", zorder=4)
    ax.set_aspect("equal")
    if wrap:
        pad = 0.02 * L.max()
        ax.set_xlim(o[0] - pad, o[0] + L[0] + pad)
        ax.set_ylim(o[1] - pad, o[1] + L[1] + pad)
    else:
        ax.autoscale_view()
    return ax


def _cell_shift(p: np.ndarray, origin, L, offset: float) -> np.ndarray:
    """Lattice translation (n, 2) that moves points ``p`` into the cell; images across y are
    offset by ``offset`` along x (Lees--Edwards)."""
    j = np.floor((p[:, 1] - origin[1]) / L[1])
    px = p[:, 0] - j * offset
    i = np.floor((px - origin[0]) / L[0])
    return np.stack([i * L[0] + j * offset, j * L[1]], axis=1)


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


# -- 3D networks ---------------------------------------------------------------------------------
def draw_network_3d(
    spec: Any,
    ax=None,
    displacement: np.ndarray | None = None,
    *,
    scale: float = 1.0,
    wrap: bool = True,
    show_cell: bool = True,
    show_crosslinks: bool = True,
    show_reference: bool | None = None,
    color: Any = "C0",
    linewidth: float = 0.8,
    crosslink_size: float = 4.0,
    crosslink_color: Any = "k",
    spring_color: Any = "C3",
):
    """Draw a 3D network on matplotlib 3D axes: filaments as lines, crosslinks as dots, the
    periodic cell as a wireframe box.

    Parameters
    ----------
    spec : ModelSpec or Model
        The network (a compiled :class:`~femld.model.Model` is drawn from its spec).
    ax : mpl_toolkits.mplot3d.Axes3D, optional
        Where to draw; default a new figure with 3D axes.
    displacement : ndarray, optional
        Node displacements [length] in the compiled model's node numbering: shape
        ``(n_nodes, k >= 3)`` (e.g. ``model.full(q).reshape(-1, model.node_dofs)``) or the
        flat full DOF vector.  In a periodic cell with strain ``gamma`` the Lees--Edwards
        offset of nodes seen through an image is added, so that the filaments stay whole.
    scale : float
        Magnification of the displacement for drawing.
    wrap : bool
        Cut the (unwrapped) filaments at the cell faces and fold the pieces back into the
        cell (by the image of the reference piece); ``False`` draws them unwrapped.
    show_cell, show_crosslinks : bool
        Draw the cell wireframe; mark crosslinked nodes (welds black, springs red with a
        line between the two ends).
    show_reference : bool, optional
        Also draw the undeformed network in light grey; default: when a displacement is given.
    color, linewidth, crosslink_size, crosslink_color, spring_color
        Style.

    Returns
    -------
    mpl_toolkits.mplot3d.Axes3D
    """
    spec = as_spec(spec)
    pc = spec.periodic
    if pc is not None:
        lo = np.asarray(pc.origin_point, float)
        size = np.asarray(pc.lengths, float)
    else:
        pts = np.concatenate([np.asarray(f.points, float) for f in spec.filaments])
        lo, size = pts.min(axis=0), np.ptp(pts, axis=0)
    gamma = float(pc.gamma) if pc is not None else 0.0
    Xs, nodes, n_nodes, Xn = _layout(spec)
    if ax is None:
        import matplotlib.pyplot as plt

        fig = plt.figure()
        ax = fig.add_subplot(projection="3d")
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    disp = [np.zeros_like(x) for x in Xs]
    if displacement is not None:
        u = np.asarray(displacement, float)
        if u.ndim == 1:
            if u.size % n_nodes:
                raise ValueError(
                    f"displacement has {u.size} entries, not a multiple of the {n_nodes} nodes"
                )
            u = u.reshape(n_nodes, -1)
        if u.shape[0] != n_nodes or u.shape[1] < 3:
            raise ValueError(f"displacement has shape {u.shape}; need (n_nodes = {n_nodes}, >= 3)")
        for k, (x, v) in enumerate(zip(Xs, nodes, strict=True)):
            d = u[v, :3].copy()
            # Lees-Edwards: a node seen through the image n_y cells up moves gamma n_y Ly more
            d[:, 0] += gamma * (x[:, 1] - Xn[v, 1])
            disp[k] = scale * d
    if show_reference is None:
        show_reference = displacement is not None
    shift_x = scale * gamma if displacement is not None else 0.0

    def pieces(cur, ref):
        if not wrap or pc is None:
            return [cur]
        return _fold(cur, ref, lo, size, shift_x)

    if show_reference:
        segs = [p for x in Xs for p in pieces(x, x)]
        ax.add_collection3d(Line3DCollection(segs, colors="0.8", linewidths=linewidth))
    segs = [p for x, d in zip(Xs, disp, strict=True) for p in pieces(x + d, x)]
    ax.add_collection3d(Line3DCollection(segs, colors=color, linewidths=linewidth))
    if show_crosslinks and spec.crosslinks:
        by_id = {f.id: k for k, f in enumerate(spec.filaments)}

        def point(fid, at):
            kk = by_id[fid]
            j = _index(at, len(Xs[kk]))
            return Xs[kk][j], Xs[kk][j] + disp[kk][j]

        weld, spring_ends, spring_lines = [], [], []
        for c in spec.crosslinks:
            ref, cur = point(*c.nodes[0])
            if c.type == "rigid":
                weld.append(_fold_point(cur, ref, lo, size, shift_x) if wrap and pc else cur)
            else:
                ref2, cur2 = point(*c.nodes[1])
                if pc is not None:  # the nearest image of the second end (as the model)
                    n = np.rint((ref2 - ref) / size)
                    ref2, cur2 = ref2 - n * size, cur2 - n * size
                    cur2[0] -= shift_x * n[1] * size[1]
                if wrap and pc is not None:
                    sh = _fold_shift(ref, lo, size, shift_x)
                    cur, cur2 = cur + sh, cur2 + sh
                spring_ends += [cur, cur2]
                spring_lines.append([cur, cur2])
        if weld:
            w = np.asarray(weld)
            ax.scatter(
                w[:, 0], w[:, 1], w[:, 2], s=crosslink_size, c=crosslink_color, depthshade=False
            )
        if spring_lines:
            ax.add_collection3d(
                Line3DCollection(spring_lines, colors=spring_color, linewidths=1.5 * linewidth)
            )
            e = np.asarray(spring_ends)
            ax.scatter(
                e[:, 0], e[:, 1], e[:, 2], s=crosslink_size, c=spring_color, depthshade=False
            )
    if show_cell:
        _draw_box(ax, lo, size)
    ax.set_xlim(lo[0], lo[0] + size[0])
    ax.set_ylim(lo[1], lo[1] + size[1])
    ax.set_zlim(lo[2], lo[2] + size[2])
    if not wrap:
        allp = np.concatenate([x + d for x, d in zip(Xs, disp, strict=True)])
        ax.set_xlim(allp[:, 0].min(), allp[:, 0].max())
        ax.set_ylim(allp[:, 1].min(), allp[:, 1].max())
        ax.set_zlim(allp[:, 2].min(), allp[:, 2].max())
    ax.set_box_aspect(tuple(size) if wrap else tuple(np.ptp(np.concatenate(Xs), axis=0)))
    # the spec's length unit (the generators' L: the filament length scale)
    ax.set_xlabel("x [L]")
    ax.set_ylabel("y [L]")
    ax.set_zlabel("z [L]")
    return ax


# -- 3D drawing helpers ---------------------------------------------------------------------------
def _layout(spec: ModelSpec):
    """Unwrapped mesh nodes of every filament, their node indices in the compiled model, the
    number of model nodes and each model node's reference position (that of its
    lowest-numbered copy, as the model keeps it): :func:`node_layout` with the filaments'
    own, unwrapped, node positions."""
    X, nodes = node_layout(spec)
    return [mesh_nodes(f) for f in spec.filaments], nodes, len(X), X


def _fold_shift(ref_point, lo, size, shift_x) -> np.ndarray:
    n = np.floor((ref_point - lo) / size)
    sh = -n * size
    sh[0] -= shift_x * n[1] * size[1]
    return sh


def _fold_point(cur, ref, lo, size, shift_x) -> np.ndarray:
    return cur + _fold_shift(ref, lo, size, shift_x)


def _fold(cur, ref, lo, size, shift_x) -> list[np.ndarray]:
    """Cut a polyline at the cell faces (by its reference points ``ref``) and fold every piece
    into the cell; the current points ``cur`` are cut at the same parameters."""
    out = []
    piece = [cur[0]]
    cell = np.floor((ref[0] - lo) / size)
    for k in range(len(ref) - 1):
        r0, r1 = ref[k], ref[k + 1]
        c0, c1 = cur[k], cur[k + 1]
        d = r1 - r0
        ts = []
        for ax in range(3):
            if d[ax] != 0.0:
                a0 = (r0[ax] - lo[ax]) / size[ax]
                a1 = (r1[ax] - lo[ax]) / size[ax]
                for m in range(int(np.floor(min(a0, a1))) + 1, int(np.floor(max(a0, a1))) + 1):
                    ts.append((m - a0) / (a1 - a0))
        for tt in sorted(ts):
            cut = c0 + tt * (c1 - c0)
            piece.append(cut)
            out.append(_shift_piece(piece, cell, size, shift_x))
            mid = r0 + min(1.0, tt + 1e-9) * d
            cell = np.floor((mid - lo) / size)
            piece = [cut]
        piece.append(c1)
    out.append(_shift_piece(piece, cell, size, shift_x))
    return out


def _shift_piece(piece, cell, size, shift_x) -> np.ndarray:
    sh = -cell * size
    sh[0] -= shift_x * cell[1] * size[1]
    return np.asarray(piece) + sh


def _draw_box(ax, lo, size) -> None:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    c = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float) * size + lo
    edges = [
        (p, q)
        for p in range(8)
        for q in range(p + 1, 8)
        if np.count_nonzero(np.abs(c[p] - c[q]) > 0) == 1
    ]
    ax.add_collection3d(
        Line3DCollection(
            [[c[p], c[q]] for p, q in edges], colors="0.4", linewidths=0.8, linestyles=":"
        )
    )
