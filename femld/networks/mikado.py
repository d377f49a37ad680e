r"""Random (Mikado) networks of straight filaments welded at their crossings.

:func:`mikado` drops straight filaments with uniformly random centres and orientations into a
rectangular box, clips them at the box edges, welds every crossing with a
:class:`~femld.scene.RigidCrosslink` and (by default) prunes everything that carries no load
between the bottom and the top edge.  :func:`from_lines` runs the same pipeline on lines the
user gives.  The result is an ordinary :class:`~femld.scene.ModelSpec` (filaments and rigid
crosslinks, no supports): save it with ``Scene(model=spec).to_yaml()``, edit it and run it like
any scene.  :func:`network_stats` summarises a network spec.

Units
-----
Lengths are in the units of the filament ``length`` (reduced units: ``length = L = 1``); the
paper's network is a ``3 L x 3 L`` box of F-actin.  ``Material.EI`` is [energy x length],
``Material.EA`` [force]; the default ``Material(EI=100, EA=1e6)`` is the paper's actin in units
of ``kT`` and ``L`` (``EI / (kT L) = 100``, ``EA L / kT = 1e6``).

Pipeline
--------
1. **Clip** every line to the box (Liang-Barsky).  Pieces shorter than ``min_segment`` are
   dropped.  End points within a round-off tolerance of an edge are put exactly on it.
2. **Cross**: all pairwise intersections, vectorised over pairs with numpy (blocks of rows,
   ``O(N^2)`` work, fine up to a few thousand filaments).  Parallel collinear lines that
   overlap have no crossing point and raise :class:`ValueError` naming the two lines; collinear
   lines that only touch end to end are welded at the touching point.
3. **Merge** (the degeneracy rule).  The junctions on one filament are ordered along it.  Two
   consecutive ones closer than ``min_segment`` would leave a near-zero-length segment, so they
   are merged into one junction that all filaments involved share.  Its position is the mean of
   the crossing points it contains, which kinks the polylines by less than ``min_segment``.  The
   extensible model allows that.  A crossing within ``min_segment`` of a filament end takes the
   end along, which drops the short end stub.  When the end lies on a box edge, the junction is
   moved onto that edge so that the node stays on the boundary.  Merging repeats until no two
   consecutive junctions on any filament are closer than ``min_segment``.
4. **Prune** (``prune=True``).  The network is a graph of junctions and segments.  Segments
   that end at a degree-1 junction are removed again and again, unless that junction lies on
   the bottom (``y = y_min``) or top (``y = y_max``) edge; such ends are dangling and carry no
   stress.  Ends on the bottom and top edges stay, because simple shear clamps them.  Then
   every connected component that does not touch both the bottom and the top edge is removed,
   because it has no load path.  The filaments are rebuilt from the remaining contiguous runs
   of segments.  A filament cut into several runs gets ids ``f7a``, ``f7b``, ...  A junction
   where only one filament is left is an ordinary polyline vertex, not a crosslink.
5. **Mesh**: each polyline segment gets ``ceil(length / element_size) >= 1`` elements
   (``Filament.element_size``).  The crosslink node index of vertex ``k`` is
   ``Filament.vertex_nodes()[k]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..scene import Filament, Material, ModelSpec, RigidCrosslink, SimpleShear, ThermalBath

__all__ = [
    "mikado",
    "from_lines",
    "network_stats",
    "NetworkStats",
    "DEFAULT_MATERIAL",
    "spec_from_paths",
]

#: the paper's F-actin in reduced units (kT = 1, L = 1): EI/(kT L) = 100, EA L/kT = 1e6
DEFAULT_MATERIAL = Material(EI=100.0, EA=1e6)

#: relative round-off tolerance of the geometry (times the box size)
_RTOL = 1e-9


# -- public API -----------------------------------------------------------------------------------
def mikado(
    n_filaments: int | None = None,
    *,
    density: float | None = None,
    length: float = 1.0,
    box: Sequence[float] = (3.0, 3.0),
    seed: int = 0,
    polydispersity: float = 0.0,
    length_distribution: str = "gamma",
    element_size: float | None = None,
    material: Material = DEFAULT_MATERIAL,
    prune: bool = True,
    min_segment: float | None = None,
    dimension: int = 2,
    bath: ThermalBath | None = None,
    element: str | None = None,
    element_options: dict[str, Any] | None = None,
    shear: SimpleShear | None = None,
) -> ModelSpec:
    r"""A random Mikado network: straight filaments welded at every crossing.

    Centres are uniform in the box and orientations uniform in ``[0, pi)``, drawn from
    ``numpy.random.default_rng(seed)`` in that order (then the lengths).  The filaments are
    clipped at the box edges, so those near the edges are shorter than drawn.  The module
    docstring describes the pipeline (merging, pruning).

    Parameters
    ----------
    n_filaments : int, optional
        Number of filaments drawn (before clipping and pruning).
    density : float, optional
        Filaments drawn per unit area [1/length^2], an alternative to ``n_filaments``:
        ``n = round(density * W * H)``.  Without either, ``density = 10 / length^2``.  That is
        well above the connectivity and rigidity percolation of Mikado networks
        (``rho L^2 ~ 5.7`` to ``6.7``), and it gives 90 filaments in the paper's 3 L x 3 L box.
    length : float
        Mean filament length ``L`` [length].
    box : (W, H) or (x_min, y_min, x_max, y_max)
        The box [length]; ``(W, H)`` means ``[0, W] x [0, H]``.
    seed : int
        Seed of the random generator.
    polydispersity : float
        Relative standard deviation of the lengths (0: all equal to ``length``).
    length_distribution : {"gamma", "lognormal"}
        Distribution of the lengths when ``polydispersity > 0``, with mean ``length`` and
        standard deviation ``polydispersity * length``.  ``gamma`` has shape
        ``1/polydispersity^2``; ``polydispersity = 1`` gives the exponential distribution of
        actin polymerised in steady state.  ``lognormal`` has
        ``sigma^2 = ln(1 + polydispersity^2)``.
    element_size : float, optional
        Largest element length ``h`` [length]; default ``length / 10``.  A huge value gives
        one element per segment between junctions.
    material : Material
        Elastic constants of every filament.  It needs ``EA``, because crosslinked networks
        are extensible models.
    prune : bool
        Remove dangling ends and pieces without a load path from bottom to top.
    min_segment : float, optional
        Junctions closer than this along a filament are merged [length].  The default is
        ``length / 100`` or a twentieth of the expected crosslink spacing
        ``l_c = pi W H / (2 n L)``, whichever is smaller, so that dense networks are not
        over-merged.  This sets the shortest element, and so the stiffness and the explicit
        time step.  A smaller value keeps the geometry more exact but makes the model
        stiffer.
    dimension : {2, 3}
        3 embeds the planar network in the plane ``z = 0`` (``beam3d``), where it can also
        fluctuate out of the plane.
    bath : ThermalBath, optional
        Passed to the model; none by default (zero temperature).
    element : str, optional
        Element type; default ``beam2d`` or ``beam3d`` to match ``dimension``.
    element_options : dict, optional
        Passed to the model (e.g. ``{"membrane": "averaged"}``).
    shear : SimpleShear, optional
        Simple-shear protocol.  An unset ``bottom`` or ``top`` is filled with the box edge.

    Returns
    -------
    ModelSpec
        Filaments ``f<i>`` (``i`` = draw index; ``f<i>a``, ``f<i>b`` when pruning split one)
        and rigid crosslinks; no supports or loads.

    Raises
    ------
    ValueError
        If nothing is left after pruning (no path from the bottom to the top edge), or if the
        arguments are inconsistent.
    """
    lo, hi = _as_box(box)
    if not (length > 0 and math.isfinite(length)):
        raise ValueError(f"length = {length}; give a positive filament length")
    area = float(np.prod(hi - lo))
    if n_filaments is not None and density is not None:
        raise ValueError("give n_filaments or density, not both")
    if n_filaments is None:
        density = 10.0 / length**2 if density is None else density
        if not density > 0:
            raise ValueError(f"density = {density}; give a positive number per unit area")
        n_filaments = round(density * area)
    if n_filaments < 1:
        raise ValueError(f"n_filaments = {n_filaments}; give at least one filament")
    if polydispersity < 0:
        raise ValueError(f"polydispersity = {polydispersity} must be >= 0 (a relative std)")
    rng = np.random.default_rng(seed)
    centres = lo + rng.random((n_filaments, 2)) * (hi - lo)
    theta = rng.random(n_filaments) * np.pi
    lengths = _draw_lengths(rng, n_filaments, length, polydispersity, length_distribution)
    half = 0.5 * lengths[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return _network(
        centres - half,
        centres + half,
        [f"f{i}" for i in range(n_filaments)],
        lo,
        hi,
        element_size=length / 10 if element_size is None else element_size,
        material=material,
        prune=prune,
        min_segment=(
            min(length / 100, np.pi * area / (2 * n_filaments * length) / 20)
            if min_segment is None
            else min_segment
        ),
        dimension=dimension,
        bath=bath,
        element=element,
        element_options=element_options,
        shear=shear,
    )


def from_lines(
    lines: Sequence[Sequence[Sequence[float]]],
    *,
    box: Sequence[float],
    ids: Sequence[str] | None = None,
    element_size: float | None = None,
    material: Material = DEFAULT_MATERIAL,
    prune: bool = True,
    min_segment: float | None = None,
    dimension: int = 2,
    bath: ThermalBath | None = None,
    element: str | None = None,
    element_options: dict[str, Any] | None = None,
    shear: SimpleShear | None = None,
) -> ModelSpec:
    """A network from user-given straight lines, by the same pipeline as :func:`mikado`.

    Parameters
    ----------
    lines : sequence of ((x0, y0), (x1, y1))
        Straight filaments [length]; they are clipped to ``box``.
    box : (W, H) or (x_min, y_min, x_max, y_max)
        The box [length].
    ids : sequence of str, optional
        Filament ids, one per line; default ``f0, f1, ...``.
    element_size : float, optional
        Largest element length [length]; default one tenth of the mean clipped line length.
    min_segment : float, optional
        Merge distance of junctions [length]; default ``1e-3 * max(W, H)``.
    material, prune, dimension, bath, element, element_options, shear
        As in :func:`mikado`.

    Raises
    ------
    ValueError
        If two lines overlap along a stretch (collinear), a line has zero length, or
        (with ``prune``) no path connects the bottom and top edges.
    """
    arr = np.asarray(lines, float)
    if arr.ndim != 3 or arr.shape[1:] != (2, 2):
        raise ValueError(
            f"lines must be a list of ((x0, y0), (x1, y1)) pairs; got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("line coordinates must be finite numbers")
    names = [f"f{i}" for i in range(len(arr))] if ids is None else [str(i) for i in ids]
    if len(names) != len(arr) or len(set(names)) != len(names):
        raise ValueError("ids must give one unique id per line")
    lo, hi = _as_box(box)
    zero = np.linalg.norm(arr[:, 1] - arr[:, 0], axis=1) <= _RTOL * np.max(hi - lo)
    if np.any(zero):
        raise ValueError(f"line {names[int(np.argmax(zero))]!r} has zero length")
    if element_size is None:
        a, b, keep = _clip(arr[:, 0], arr[:, 1], lo, hi)
        ln = np.linalg.norm(b - a, axis=1)[keep]
        element_size = float(ln.mean()) / 10 if len(ln) else 1.0
    return _network(
        arr[:, 0],
        arr[:, 1],
        names,
        lo,
        hi,
        element_size=element_size,
        material=material,
        prune=prune,
        min_segment=1e-3 * float(np.max(hi - lo)) if min_segment is None else min_segment,
        dimension=dimension,
        bath=bath,
        element=element,
        element_options=element_options,
        shear=shear,
    )


@dataclass(frozen=True)
class NetworkStats:
    """Size and connectivity of a network spec (see :func:`network_stats`).

    Attributes
    ----------
    n_filaments, n_crosslinks, n_elements : int
        Counts in the spec.
    n_nodes : int
        Mesh nodes after welding (what the compiled model has).
    total_length : float
        Summed filament contour length [length].
    mean_segment_length : float
        Mean length of the polyline segments (between consecutive vertices) [length].
    mean_crosslink_spacing : float
        Mean arc length between consecutive crosslinked nodes along a filament [length]
        (``nan`` without two crosslinks on one filament).
    connectivity : float
        Mean coordination ``z`` of the crosslinks: the number of filament arms that meet at a
        crosslink (2 for a filament passing through, 1 for a filament ending there), averaged
        over the crosslinks (``nan`` without crosslinks).  A crossing of two filaments has
        ``z = 4``.
    bounds : tuple
        ``(x_min, y_min, x_max, y_max)`` of all filament points [length].
    """

    n_filaments: int
    n_crosslinks: int
    n_elements: int
    n_nodes: int
    total_length: float
    mean_segment_length: float
    mean_crosslink_spacing: float
    connectivity: float
    bounds: tuple[float, float, float, float]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def __str__(self) -> str:
        return (
            f"{self.n_filaments} filaments, {self.n_crosslinks} crosslinks, "
            f"{self.n_elements} elements, {self.n_nodes} nodes; total length "
            f"{self.total_length:.4g}, mean segment {self.mean_segment_length:.4g}, mean "
            f"crosslink spacing {self.mean_crosslink_spacing:.4g}, z = {self.connectivity:.3f}"
        )


def network_stats(spec: ModelSpec) -> NetworkStats:
    """Count filaments, crosslinks, elements and welded nodes of ``spec``, and measure it.

    Works on any :class:`~femld.scene.ModelSpec`, not only generated ones.  No compilation is
    needed, so a network without supports works too.

    Returns
    -------
    NetworkStats
    """
    fil = spec.filaments
    n_nodes_f = [f.total_elements + 1 for f in fil]
    offset = np.concatenate([[0], np.cumsum(n_nodes_f)])
    index = {f.id: k for k, f in enumerate(fil)}

    def node(fid, at) -> int:
        k = index[fid]
        j = 0 if at == "start" else n_nodes_f[k] - 1 if at == "end" else int(at)
        return int(offset[k] + j)

    rows, cols = [], []
    xl_nodes: set[int] = set()
    for c in spec.crosslinks:
        ids = [node(f, at) for f, at in c.nodes]
        xl_nodes.update(ids)
        rows += ids[1:]
        cols += ids[:-1]
    n_total = int(offset[-1])
    labels = _components(n_total, np.asarray(rows, int), np.asarray(cols, int))
    n_nodes = int(labels.max()) + 1 if n_total else 0

    seg = np.concatenate([np.asarray(f.segment_lengths()) for f in fil])
    spacing = []
    arms: dict[int, int] = {}
    for k, f in enumerate(fil):
        # arc length of every mesh node, from the per-segment element counts
        s = [0.0]
        for ln, c in zip(f.segment_lengths(), f.segment_counts(), strict=True):
            s += list(s[-1] + ln * np.arange(1, c + 1) / c)
        local = [j for j in range(n_nodes_f[k]) if offset[k] + j in xl_nodes]
        spacing += [s[b] - s[a] for a, b in zip(local[:-1], local[1:], strict=False)]
        for j in local:
            lab = int(labels[offset[k] + j])
            arms[lab] = arms.get(lab, 0) + (1 if j in (0, n_nodes_f[k] - 1) else 2)
    pts = np.concatenate([np.asarray(f.points)[:, :2] for f in fil])
    return NetworkStats(
        n_filaments=len(fil),
        n_crosslinks=len(spec.crosslinks),
        n_elements=sum(f.total_elements for f in fil),
        n_nodes=n_nodes,
        total_length=float(seg.sum()),
        mean_segment_length=float(seg.mean()),
        mean_crosslink_spacing=float(np.mean(spacing)) if spacing else math.nan,
        connectivity=float(np.mean(list(arms.values()))) if arms else math.nan,
        bounds=(*map(float, pts.min(axis=0)), *map(float, pts.max(axis=0))),
    )


# -- pipeline -------------------------------------------------------------------------------------
def _as_box(box: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    b = [float(v) for v in box]
    if len(b) == 2:
        lo, hi = np.zeros(2), np.array(b)
    elif len(b) == 4:
        lo, hi = np.array(b[:2]), np.array(b[2:])
    else:
        raise ValueError(f"box = {box}; give (W, H) or (x_min, y_min, x_max, y_max)")
    if not np.all(np.isfinite(b)) or np.any(hi <= lo):
        raise ValueError(f"box = {box} is empty; need x_max > x_min and y_max > y_min")
    return lo, hi


def _draw_lengths(rng, n: int, mean: float, cv: float, dist: str) -> np.ndarray:
    if dist not in ("gamma", "lognormal"):
        raise ValueError(f"length_distribution = {dist!r}; use 'gamma' or 'lognormal'")
    if cv == 0:
        return np.full(n, mean)
    if dist == "gamma":
        return rng.gamma(1.0 / cv**2, mean * cv**2, n)
    s2 = math.log1p(cv**2)
    return rng.lognormal(math.log(mean) - 0.5 * s2, math.sqrt(s2), n)


def _clip(p0: np.ndarray, p1: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = 0.0):
    """Liang-Barsky clipping of segments ``p0 -> p1`` (n, 2) to the box; vectorised."""
    d = p1 - p0
    t0 = np.zeros(len(p0))
    t1 = np.ones(len(p0))
    inside = np.ones(len(p0), bool)
    for ax in (0, 1):
        for p, q in ((-d[:, ax], p0[:, ax] - lo[ax]), (d[:, ax], hi[ax] - p0[:, ax])):
            par = p == 0
            inside &= ~(par & (q < -tol))
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(par, 0.0, q / np.where(par, 1.0, p))
            t0 = np.where(p < 0, np.maximum(t0, r), t0)
            t1 = np.where(p > 0, np.minimum(t1, r), t1)
    inside &= t0 <= t1
    return p0 + t0[:, None] * d, p0 + t1[:, None] * d, inside


def _crossings(a: np.ndarray, b: np.ndarray, names: list[str], tol: float):
    """All pairwise intersections of the segments ``a -> b``.

    Returns ``(i, j, t, u)``: segment ``i`` meets ``j > i`` at ``a_i + t d_i = a_j + u d_j``
    with ``t, u`` in ``[0, 1]``.  Vectorised over blocks of rows so that memory stays
    ``O(block x n)``.
    """
    n = len(a)
    d = b - a
    ln = np.linalg.norm(d, axis=1)
    out = ([], [], [], [])
    block = max(1, min(n, 2_000_000 // max(n, 1)))
    for r0 in range(0, n, block):
        r1 = min(n, r0 + block)
        ii, jj = np.nonzero(np.arange(r0, r1)[:, None] < np.arange(r0, n)[None, :])
        ii += r0
        jj += r0
        if len(ii) == 0:
            continue
        # cheap bounding-box rejection first: most pairs of a sparse network are far apart
        bb_lo, bb_hi = np.minimum(a, b), np.maximum(a, b)
        near = np.all((bb_lo[ii] <= bb_hi[jj] + tol) & (bb_lo[jj] <= bb_hi[ii] + tol), axis=1)
        ii, jj = ii[near], jj[near]
        r, s = d[ii], d[jj]
        qp = a[jj] - a[ii]
        den = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
        par = np.abs(den) <= 1e-12 * ln[ii] * ln[jj]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / den
            u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / den
        et, eu = tol / ln[ii], tol / ln[jj]
        hit = ~par & (t >= -et) & (t <= 1 + et) & (u >= -eu) & (u <= 1 + eu)
        for lst, v in zip(out, (ii[hit], jj[hit], t[hit], u[hit]), strict=True):
            lst.append(v)
        if np.any(par):
            pi, pj = ii[par], jj[par]
            rr, ss, qq = r[par], s[par], qp[par]
            dist = np.abs(qq[:, 0] * rr[:, 1] - qq[:, 1] * rr[:, 0]) / ln[pi]
            col = dist <= tol
            l2 = ln[pi] ** 2
            ta = np.einsum("ij,ij->i", qq, rr) / l2
            tb = np.einsum("ij,ij->i", qq + ss, rr) / l2
            lo_t = np.maximum(0.0, np.minimum(ta, tb))
            hi_t = np.minimum(1.0, np.maximum(ta, tb))
            overlap = (hi_t - lo_t) * ln[pi]
            bad = col & (overlap > tol)
            if np.any(bad):
                k = int(np.argmax(bad))
                raise ValueError(
                    f"filaments {names[pi[k]]!r} and {names[pj[k]]!r} are collinear and "
                    f"overlap along a length {overlap[k]:.6g}: their crossing is not a point. "
                    "Join them into one line or move one of them"
                )
            touch = col & (overlap >= -tol)
            if np.any(touch):
                tt = np.clip(0.5 * (lo_t + hi_t), 0.0, 1.0)[touch]
                pi, pj = pi[touch], pj[touch]
                pt = a[pi] + tt[:, None] * d[pi]
                uu = np.einsum("ij,ij->i", pt - a[pj], d[pj]) / ln[pj] ** 2
                for lst, v in zip(out, (pi, pj, tt, uu), strict=True):
                    lst.append(v)
    i, j, t, u = (np.concatenate(v) if v else np.zeros(0) for v in out)
    return i.astype(np.int64), j.astype(np.int64), np.clip(t, 0, 1), np.clip(u, 0, 1)


def _components(n: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Connected-component label of each of ``n`` vertices given undirected edges."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _network(
    p0,
    p1,
    names,
    lo,
    hi,
    *,
    element_size,
    material,
    prune,
    min_segment,
    dimension,
    bath,
    element,
    element_options,
    shear,
) -> ModelSpec:
    if material.EA is None:
        raise ValueError(
            "a crosslinked network needs an extensible material: give material.EA "
            "(e.g. Material(EI=100, EA=1e6))"
        )
    if not element_size > 0:
        raise ValueError(f"element_size = {element_size}; give a positive element length")
    if not min_segment > 0:
        raise ValueError(f"min_segment = {min_segment}; give a positive merge distance")
    scale = float(np.max(hi - lo))
    tol = _RTOL * scale
    a, b, keep = _clip(np.asarray(p0, float), np.asarray(p1, float), lo, hi, tol)
    keep &= np.linalg.norm(b - a, axis=1) >= min_segment
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        raise ValueError(
            f"no filament longer than min_segment = {min_segment} lies inside the box "
            f"{lo.tolist()} - {hi.tolist()}; use more or longer filaments"
        )
    a, b = _snap(a[idx], lo, hi, tol), _snap(b[idx], lo, hi, tol)
    names = [names[k] for k in idx]
    pos, paths = _junction_graph(a, b, names, lo, hi, min_segment, tol)
    if not paths:
        raise ValueError("every filament collapsed into a single junction; lower min_segment")
    if prune:
        paths = _prune(pos, paths, names, lo, hi, tol)
    if shear is not None:
        fill = {k: v for k, v in (("bottom", lo[1]), ("top", hi[1])) if getattr(shear, k) is None}
        shear = shear.model_copy(update={k: float(v) for k, v in fill.items()})
    return spec_from_paths(
        pos,
        paths,
        names=names,
        material=material,
        element_size=element_size,
        dimension=dimension,
        bath=bath,
        element=element,
        element_options=element_options,
        shear=shear,
    )


def _snap(p: np.ndarray, lo, hi, tol) -> np.ndarray:
    """Put coordinates within ``tol`` of a box edge exactly on it (boundary tests are exact)."""
    p = p.copy()
    for ax in (0, 1):
        p[np.abs(p[:, ax] - lo[ax]) <= tol, ax] = lo[ax]
        p[np.abs(p[:, ax] - hi[ax]) <= tol, ax] = hi[ax]
    return p


def _junction_graph(a, b, names, lo, hi, min_segment, tol):
    """Junction positions and, per filament, the ordered junctions along it (merge rule)."""
    nf = len(a)
    ln = np.linalg.norm(b - a, axis=1)
    ci, cj, ct, cu = _crossings(a, b, names, tol)
    nc = len(ci)
    # junction candidates: crossings first, then the two ends of every filament
    node_pos = np.concatenate([a[ci] + ct[:, None] * (b[ci] - a[ci]), a, b])
    is_cross = np.arange(len(node_pos)) < nc
    ends = np.arange(nf)
    inc_fil = np.concatenate([ci, cj, ends, ends])
    inc_s = np.concatenate([ct * ln[ci], cu * ln[cj], np.zeros(nf), ln])
    inc_node = np.concatenate([np.arange(nc), np.arange(nc), nc + ends, nc + nf + ends])
    # ends sitting on an edge pull their junction onto the edge
    on_edge = [
        (ax, val, ~is_cross & (np.abs(node_pos[:, ax] - val) <= tol))
        for ax in (0, 1)
        for val in (lo[ax], hi[ax])
    ]
    n_nodes = len(node_pos)
    rows = np.zeros(0, np.int64)
    cols = np.zeros(0, np.int64)
    for _ in range(n_nodes + 1):  # clusters only grow, so this terminates
        labels = _components(n_nodes, rows, cols)
        n_cl = int(labels.max()) + 1
        wc = is_cross.astype(float)
        nc_cl = np.bincount(labels, wc, n_cl)
        n_all = np.bincount(labels, None, n_cl)
        pos = np.empty((n_cl, 2))
        for ax in (0, 1):
            sc = np.bincount(labels, wc * node_pos[:, ax], n_cl)
            sa = np.bincount(labels, node_pos[:, ax], n_cl)
            pos[:, ax] = np.where(nc_cl > 0, sc / np.maximum(nc_cl, 1), sa / n_all)
        for ax, val, flag in on_edge:
            pos[np.bincount(labels, flag, n_cl) > 0, ax] = val
        pos = _snap(pos, lo, hi, tol)
        # one vertex per (filament, junction), ordered by mean arc length along the filament
        lab = labels[inc_node]
        key = inc_fil * n_cl + lab
        uk, inv = np.unique(key, return_inverse=True)
        ms = np.bincount(inv, inc_s) / np.bincount(inv)
        vf, vl = uk // n_cl, uk % n_cl
        order = np.lexsort((ms, vf))
        vf, vl = vf[order], vl[order]
        same = vf[1:] == vf[:-1]
        gap = np.linalg.norm(pos[vl[1:]] - pos[vl[:-1]], axis=1)
        short = same & (gap < min_segment)
        if not np.any(short):
            break
        # representatives in node space so the next labelling unites the clusters
        rep = np.zeros(n_cl, np.int64)
        rep[labels[::-1]] = np.arange(n_nodes)[::-1]
        rows = np.concatenate([rows, rep[vl[:-1][short]]])
        cols = np.concatenate([cols, rep[vl[1:][short]]])
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    stops = np.concatenate([starts[1:], [len(vf)]])
    paths = [(int(vf[s]), vl[s:e]) for s, e in zip(starts, stops, strict=True) if e - s >= 2]
    return pos, paths


def _prune(pos, paths, names, lo, hi, tol):
    """Drop dangling arms and components without a bottom-to-top load path (module doc)."""
    fil = np.concatenate([np.full(len(v) - 1, k) for k, (_, v) in enumerate(paths)])
    seg = np.concatenate([np.arange(len(v) - 1) for _, v in paths])
    u = np.concatenate([v[:-1] for _, v in paths])
    w = np.concatenate([v[1:] for _, v in paths])
    nv = len(pos)
    bottom = np.abs(pos[:, 1] - lo[1]) <= tol
    top = np.abs(pos[:, 1] - hi[1]) <= tol
    anchored = bottom | top
    alive = np.ones(len(u), bool)
    while True:  # each round peels one segment off every dangling arm
        deg = np.bincount(u[alive], None, nv) + np.bincount(w[alive], None, nv)
        loose = (deg == 1) & ~anchored
        kill = alive & (loose[u] | loose[w])
        if not np.any(kill):
            break
        alive &= ~kill
    lab = _components(nv, u[alive], w[alive])
    n_lab = int(lab.max()) + 1
    has_b = np.bincount(lab[bottom], None, n_lab) > 0
    has_t = np.bincount(lab[top], None, n_lab) > 0
    alive &= (has_b & has_t)[lab[u]]
    if not np.any(alive):
        raise ValueError(
            f"no filament path connects the bottom (y = {lo[1]:g}) and top (y = {hi[1]:g}) "
            "edges of the box, so the network carries no load in shear; use more filaments "
            "(higher density), longer filaments or a lower box, or prune=False"
        )
    f, s, uu, ww = fil[alive], seg[alive], u[alive], w[alive]
    brk = np.flatnonzero(np.concatenate([[True], (f[1:] != f[:-1]) | (s[1:] != s[:-1] + 1)]))
    stop = np.concatenate([brk[1:], [len(f)]])
    runs: dict[int, list[np.ndarray]] = {}
    for r0, r1 in zip(brk, stop, strict=True):
        runs.setdefault(int(f[r0]), []).append(np.concatenate([[uu[r0]], ww[r0:r1]]))
    out = []
    for k, rs in runs.items():
        fi = paths[k][0]
        for m, v in enumerate(rs):
            out.append((fi if len(rs) == 1 else (fi, _suffix(m)), v))
    return out


def _suffix(m: int) -> str:
    """a, b, ..., z, aa, ab, ... for the pieces of one split filament."""
    s = ""
    m += 1
    while m:
        m, r = divmod(m - 1, 26)
        s = chr(97 + r) + s
    return s


def spec_from_paths(
    pos: np.ndarray,
    paths: Sequence[tuple[Any, np.ndarray]],
    *,
    names: Sequence[str] | None = None,
    material: Material,
    element_size: float,
    dimension: int = 2,
    bath: ThermalBath | None = None,
    element: str | None = None,
    element_options: dict[str, Any] | None = None,
    shear: SimpleShear | None = None,
) -> ModelSpec:
    """Filaments through shared vertices, welded wherever two or more of them meet.

    Parameters
    ----------
    pos : ndarray (n_vertices, 2)
        Vertex coordinates [length].
    paths : sequence of (id, vertex indices)
        One filament per path.  The id is a str, or ``int`` (an index into ``names``), or
        ``(int, suffix)``.  Each vertex appears at most once per path.
    """
    if dimension not in (2, 3):
        raise ValueError(f"dimension = {dimension}; use 2 or 3")
    filaments = []
    at: dict[int, list[tuple[str, int]]] = {}
    for key, verts in paths:
        if isinstance(key, tuple):
            fid = f"{names[key[0]]}{key[1]}"
        else:
            fid = names[key] if isinstance(key, int | np.integer) else str(key)
        pts = pos[verts]
        if dimension == 3:
            pts = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
        f = Filament(id=fid, points=pts.tolist(), element_size=element_size, material=material)
        filaments.append(f)
        for v, node in zip(verts, f.vertex_nodes(), strict=True):
            at.setdefault(int(v), []).append((fid, node))
    crosslinks = [
        RigidCrosslink(type="rigid", nodes=nodes)
        for _, nodes in sorted(at.items())
        if len(nodes) >= 2
    ]
    return ModelSpec(
        dimension=dimension,
        element=element or ("beam2d" if dimension == 2 else "beam3d"),
        bath=bath,
        filaments=filaments,
        crosslinks=crosslinks,
        shear=shear,
        element_options=dict(element_options or {}),
    )
