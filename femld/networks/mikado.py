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

Periodic cell
-------------
``mikado(..., periodic=True)`` (and ``from_lines(..., periodic=True)``) builds the network in
a periodic (Lees--Edwards) cell ``box`` instead, with ``model.periodic`` set and no
``model.shear``, so that it has no edges at all:

1. **No clipping**.  Every filament stays one straight segment, given unwrapped: it may reach
   past the cell (its points lie outside it), as :class:`~femld.scene.PeriodicCell` expects.
2. **Cross** every filament with every periodic image of every other filament (and of itself,
   which only matters for a collinear overlap), vectorised over pairs like the box case.  Each
   crossing becomes a polyline vertex on both filaments, at the two points (which differ by a
   lattice vector ``n L``) where the filaments meet the crossing, and a rigid crosslink welds
   the two nodes: the model welds nodes that coincide modulo the cell.  Two filaments may meet
   several times at different images, and a filament may meet the same junction at two images.
3. **Merge** as in the box (closer than ``min_segment`` along a filament), with every junction a
   point of the cell: a merged junction is the mean of its crossings taken in one frame (the
   copies nearest to one of them), and each filament's vertex is that point plus its own
   lattice vector, so the polylines stay unwrapped.
4. **Prune** (``prune=True``).  The junction graph lives on a torus: lifting it into the plane
   along a spanning forest, a cycle that does not close leads from a junction to one of its
   images.  The component whose such cycles reach images in two independent directions (it
   is connected to its own images in x and in y: it spans the cell) is kept, every other one
   dropped.  Finite clusters would be free to translate and rotate (the model refuses them as
   under-constrained); a strip that wraps one way only carries no load across the other.  On
   a torus at most one component can span both ways (any other cycle would have to cross it),
   so the result is one connected network.  Dangling ends (the segments beyond the last
   crosslink of a filament) are kept by default (``keep_dangling``): they carry no load in the
   linear response (:func:`femld.networks.periodic.periodic_modulus` is the same without them
   to round-off) and only add slow thermal modes, but they are the physical filament ends;
   ``keep_dangling=False`` peels them off as in the box.
5. **Mesh** as in the box, with ``element_size`` capped at half the smaller cell length so that
   no element meets its own image (the model requires it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..periodic import image_index, nearest_image
from ..scene import (
    Filament,
    Material,
    ModelSpec,
    PeriodicCell,
    RigidCrosslink,
    SimpleShear,
    ThermalBath,
)
from .graph import components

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
    periodic: bool = False,
    gamma: float = 0.0,
    keep_dangling: bool | None = None,
) -> ModelSpec:
    r"""A random Mikado network: straight filaments welded at every crossing.

    Centres are uniform in the box and orientations uniform in ``[0, pi)``, drawn from
    ``numpy.random.default_rng(seed)`` in that order (then the lengths).  The filaments are
    clipped at the box edges, so those near the edges are shorter than drawn.  With
    ``periodic=True`` the box is a periodic cell instead: the same draws give straight,
    unclipped filaments (which may reach past the cell and be longer than it) welded at every
    crossing with each other's periodic images.  The module docstring describes both pipelines
    (merging, pruning).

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
        Box: remove dangling ends and pieces without a load path from bottom to top.
        Periodic: keep only the component that spans the cell in both directions (the only
        one that compiles without supports); ``prune=False`` keeps every cluster, and a
        finite one makes :meth:`~femld.model.Model.from_spec` refuse the model as
        under-constrained.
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
        Not with ``periodic``.
    periodic : bool
        Build the network in the periodic (Lees--Edwards) cell ``box`` (``origin + [0, W) x
        [0, H)``), 2D only: the spec gets ``model.periodic`` and no ``model.shear``.
        ``element_size`` is capped at half the smaller cell length (no element may meet its
        own image).
    gamma : float
        Lees--Edwards strain ``periodic.gamma`` of the cell (``periodic`` only); the reference
        geometry is the unsheared cell.
    keep_dangling : bool, optional
        Keep the segments beyond the last crosslink of each filament.  Default: False in the
        box (``prune`` removes them), True in a periodic cell (see the module docstring).

    Returns
    -------
    ModelSpec
        Filaments ``f<i>`` (``i`` = draw index; ``f<i>a``, ``f<i>b`` when pruning split one)
        and rigid crosslinks; no supports or loads.  Periodic: with
        ``periodic = PeriodicCell(box=[W, H], gamma=gamma, origin=[x_min, y_min])``.

    Raises
    ------
    ValueError
        If nothing is left after pruning (no path from the bottom to the top edge; periodic:
        no cluster that spans the cell in both directions), or if the arguments are
        inconsistent.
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
        periodic=periodic,
        gamma=gamma,
        keep_dangling=keep_dangling,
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
    periodic: bool = False,
    gamma: float = 0.0,
    keep_dangling: bool | None = None,
) -> ModelSpec:
    """A network from user-given straight lines, by the same pipeline as :func:`mikado`.

    Parameters
    ----------
    lines : sequence of ((x0, y0), (x1, y1))
        Straight filaments [length]; they are clipped to ``box`` (periodic: unwrapped, as
        given).
    box : (W, H) or (x_min, y_min, x_max, y_max)
        The box [length].
    ids : sequence of str, optional
        Filament ids, one per line; default ``f0, f1, ...``.
    element_size : float, optional
        Largest element length [length]; default one tenth of the mean clipped line length.
    min_segment : float, optional
        Merge distance of junctions [length]; default ``1e-3 * max(W, H)``.
    material, prune, dimension, bath, element, element_options, shear, periodic, gamma
        As in :func:`mikado`.
    keep_dangling
        As in :func:`mikado`.

    Raises
    ------
    ValueError
        If two lines (periodic: or their images) overlap along a stretch (collinear), a line
        has zero length, or (with ``prune``) no path connects the bottom and top edges
        (periodic: no cluster spans the cell in both directions).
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
        if periodic:  # unclipped
            ln = np.linalg.norm(arr[:, 1] - arr[:, 0], axis=1)
        else:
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
        periodic=periodic,
        gamma=gamma,
        keep_dangling=keep_dangling,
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
        ``(x_min, y_min, x_max, y_max)`` of all filament points [length].  In a periodic cell
        the filaments are unwrapped, so this may reach past the cell.
    area : float
        The area the densities refer to [length^2]: ``Lx Ly`` of a periodic cell, else the
        area of ``bounds`` (the box, for a generated box network that spans it).
    length_density : float
        Filament length per unit area ``rho = total_length / area`` [1/length].
    crosslink_density : float
        Distinct welded junctions per unit area [1/length^2].
    mesh_size : float
        ``pi / (2 rho)`` [length]: the mean distance between filaments along a straight line
        through an isotropic network (by Crofton's formula a line of length ``l`` crosses
        ``2 rho l / pi`` filaments on average); for a Mikado network also the expected
        crosslink spacing.
    cell : tuple or None
        ``(x_min, y_min, x_max, y_max)`` of the periodic cell [length]; None for a box.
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
    area: float = math.nan
    length_density: float = math.nan
    crosslink_density: float = math.nan
    mesh_size: float = math.nan
    cell: tuple[float, float, float, float] | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def __str__(self) -> str:
        text = (
            f"{self.n_filaments} filaments, {self.n_crosslinks} crosslinks, "
            f"{self.n_elements} elements, {self.n_nodes} nodes; total length "
            f"{self.total_length:.4g}, mean segment {self.mean_segment_length:.4g}, mean "
            f"crosslink spacing {self.mean_crosslink_spacing:.4g}, z = {self.connectivity:.3f}"
        )
        if self.cell is not None:
            W, H = self.cell[2] - self.cell[0], self.cell[3] - self.cell[1]
            text += (
                f"; periodic cell {W:.4g} x {H:.4g}, length density {self.length_density:.4g}, "
                f"mesh size {self.mesh_size:.4g}"
            )
        return text


def network_stats(spec: ModelSpec) -> NetworkStats:
    """Count filaments, crosslinks, elements and welded nodes of ``spec``, and measure it.

    Works on any :class:`~femld.scene.ModelSpec`, not only generated ones.  No compilation is
    needed, so a network without supports works too.  Every measure is local to the crosslinks
    and filaments, so a periodic cell (``spec.periodic``) needs no special treatment apart
    from its area: nodes welded across the cell faces count as one junction, a filament
    through a face is one filament, and the densities refer to ``Lx Ly``.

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
        if c.type == "rigid":  # a spring keeps its two nodes apart
            rows += ids[1:]
            cols += ids[:-1]
    n_total = int(offset[-1])
    labels = components(n_total, np.asarray(rows, int), np.asarray(cols, int))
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
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cell = None
    if spec.periodic is not None:
        o = np.asarray(spec.periodic.origin_point[:2], float)
        L = np.asarray(spec.periodic.lengths[:2], float)
        cell = (*map(float, o), *map(float, o + L))
        area = float(np.prod(spec.periodic.lengths))
    else:
        area = float(np.prod(hi - lo))
    rho = float(seg.sum()) / area if area > 0 else math.nan
    return NetworkStats(
        n_filaments=len(fil),
        n_crosslinks=len(spec.crosslinks),
        n_elements=sum(f.total_elements for f in fil),
        n_nodes=n_nodes,
        total_length=float(seg.sum()),
        mean_segment_length=float(seg.mean()),
        mean_crosslink_spacing=float(np.mean(spacing)) if spacing else math.nan,
        connectivity=float(np.mean(list(arms.values()))) if arms else math.nan,
        bounds=(*map(float, lo), *map(float, hi)),
        area=area,
        length_density=rho,
        crosslink_density=len(arms) / area if area > 0 else math.nan,
        mesh_size=math.pi / (2 * rho) if rho > 0 else math.nan,
        cell=cell,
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

        def label(k, ii=ii, jj=jj):
            return f"filaments {names[ii[k]]!r} and {names[jj[k]]!r}"

        k, t, u = _intersect(a[ii], d[ii], ln[ii], a[jj], d[jj], ln[jj], tol, label)
        for lst, v in zip(out, (ii[k], jj[k], t, u), strict=True):
            lst.append(v)
    i, j, t, u = (np.concatenate(v) if v else np.zeros(0) for v in out)
    return i.astype(np.int64), j.astype(np.int64), np.clip(t, 0, 1), np.clip(u, 0, 1)


def _intersect(pa, r, lr, qa, s, ls, tol, label):
    """Intersections of the segment pairs ``pa + t r`` and ``qa + u s`` (rows of (m, 2) arrays).

    ``lr, ls`` are the lengths ``|r|, |s|``.  Returns ``(k, t, u)``: the pairs ``k`` that meet
    and their parameters.  Collinear pairs that touch end to end meet at the touching point;
    collinear pairs that overlap along a stretch raise :class:`ValueError` naming
    ``label(k)``.
    """
    qp = qa - pa
    den = r[:, 0] * s[:, 1] - r[:, 1] * s[:, 0]
    par = np.abs(den) <= 1e-12 * lr * ls
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[:, 0] * s[:, 1] - qp[:, 1] * s[:, 0]) / den
        u = (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / den
    et, eu = tol / lr, tol / ls
    hit = ~par & (t >= -et) & (t <= 1 + et) & (u >= -eu) & (u <= 1 + eu)
    out_k, out_t, out_u = [np.flatnonzero(hit)], [t[hit]], [u[hit]]
    if np.any(par):
        pk = np.flatnonzero(par)
        rr, ss, qq = r[pk], s[pk], qp[pk]
        dist = np.abs(qq[:, 0] * rr[:, 1] - qq[:, 1] * rr[:, 0]) / lr[pk]
        col = dist <= tol
        l2 = lr[pk] ** 2
        ta = np.einsum("ij,ij->i", qq, rr) / l2
        tb = np.einsum("ij,ij->i", qq + ss, rr) / l2
        lo_t = np.maximum(0.0, np.minimum(ta, tb))
        hi_t = np.minimum(1.0, np.maximum(ta, tb))
        overlap = (hi_t - lo_t) * lr[pk]
        bad = col & (overlap > tol)
        if np.any(bad):
            m = int(np.argmax(bad))
            raise ValueError(
                f"{label(pk[m])} are collinear and overlap along a length {overlap[m]:.6g}: "
                "their crossing is not a point. Join them into one line or move one of them"
            )
        touch = col & (overlap >= -tol)
        if np.any(touch):
            tt = np.clip(0.5 * (lo_t + hi_t), 0.0, 1.0)[touch]
            kk = pk[touch]
            pt = pa[kk] + tt[:, None] * r[kk]
            uu = np.einsum("ij,ij->i", pt - qa[kk], s[kk]) / ls[kk] ** 2
            out_k.append(kk)
            out_t.append(tt)
            out_u.append(uu)
    return np.concatenate(out_k), np.concatenate(out_t), np.concatenate(out_u)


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
    periodic=False,
    gamma=0.0,
    keep_dangling=None,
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
    if periodic:
        if shear is not None:
            raise ValueError(
                "a periodic cell is sheared through gamma (Lees-Edwards), not through the box "
                "protocol shear=SimpleShear(...); drop shear"
            )
        if dimension != 2:
            raise ValueError(
                f"dimension = {dimension}: the periodic Mikado cell is 2D; use dimension=2"
            )
        return _periodic_network(
            np.asarray(p0, float),
            np.asarray(p1, float),
            names,
            lo,
            hi,
            element_size=element_size,
            material=material,
            prune=prune,
            keep_dangling=True if keep_dangling is None else bool(keep_dangling),
            min_segment=min_segment,
            bath=bath,
            element=element,
            element_options=element_options,
            gamma=float(gamma),
        )
    if gamma != 0.0:
        raise ValueError(
            f"gamma = {gamma} is the Lees-Edwards strain of a periodic cell; give periodic=True, "
            "or shear=SimpleShear(gamma=...) for the box"
        )
    keep_dangling = bool(keep_dangling)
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
        paths = _prune(pos, paths, names, lo, hi, tol, keep_dangling)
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
        labels = components(n_nodes, rows, cols)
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


def _prune(pos, paths, names, lo, hi, tol, keep_dangling=False):
    """Drop dangling arms and components without a bottom-to-top load path (module doc)."""
    u = np.concatenate([v[:-1] for _, v in paths])
    w = np.concatenate([v[1:] for _, v in paths])
    nv = len(pos)
    bottom = np.abs(pos[:, 1] - lo[1]) <= tol
    top = np.abs(pos[:, 1] - hi[1]) <= tol
    alive = np.ones(len(u), bool) if keep_dangling else _peel(nv, u, w, bottom | top)
    lab = components(nv, u[alive], w[alive])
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
    return _split_runs(paths, alive)


def _peel(nv: int, u: np.ndarray, w: np.ndarray, anchored: np.ndarray) -> np.ndarray:
    """Live-segment mask after removing dangling arms (segments ``u -> w`` ending at a
    degree-1 junction that is not ``anchored``), again and again."""
    alive = np.ones(len(u), bool)
    while True:  # each round peels one segment off every dangling arm
        deg = np.bincount(u[alive], None, nv) + np.bincount(w[alive], None, nv)
        loose = (deg == 1) & ~anchored
        kill = alive & (loose[u] | loose[w])
        if not np.any(kill):
            return alive
        alive &= ~kill


def _split_runs(paths, alive: np.ndarray) -> list:
    """The contiguous runs of live segments of every path, as new paths.

    ``paths`` holds ``(key, vertices, *per-vertex arrays)``; ``alive`` flags the segments of
    all paths in order.  A path cut into several runs gives keys ``(key, "a")``,
    ``(key, "b")``, ...
    """
    fil = np.concatenate([np.full(len(p[1]) - 1, k) for k, p in enumerate(paths)])
    seg = np.concatenate([np.arange(len(p[1]) - 1) for p in paths])
    f, s = fil[alive], seg[alive]
    brk = np.flatnonzero(np.concatenate([[True], (f[1:] != f[:-1]) | (s[1:] != s[:-1] + 1)]))
    stop = np.concatenate([brk[1:], [len(f)]])
    runs: dict[int, list[tuple[int, int]]] = {}
    for r0, r1 in zip(brk, stop, strict=True):
        runs.setdefault(int(f[r0]), []).append((int(s[r0]), int(s[r1 - 1]) + 2))
    out = []
    for k, rs in runs.items():
        key, *arrays = paths[k]
        for m, (v0, v1) in enumerate(rs):
            piece = key if len(rs) == 1 else (key, _suffix(m))
            out.append((piece, *(x[v0:v1] for x in arrays)))
    return out


# -- periodic cell --------------------------------------------------------------------------------
def _periodic_network(
    p0,
    p1,
    names,
    lo,
    hi,
    *,
    element_size,
    material,
    prune,
    keep_dangling,
    min_segment,
    bath,
    element,
    element_options,
    gamma,
) -> ModelSpec:
    """The periodic pipeline (module doc, "Periodic cell"): cross, merge, prune, mesh."""
    box = hi - lo
    tol = _RTOL * float(np.max(box))
    keep = np.linalg.norm(p1 - p0, axis=1) >= min_segment
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        raise ValueError(
            f"no filament is longer than min_segment = {min_segment}; use longer filaments"
        )
    names = [names[k] for k in idx]
    pos, paths = _periodic_junction_graph(p0[idx], p1[idx], names, lo, box, min_segment, tol)
    if not paths:
        raise ValueError("every filament collapsed into a single junction; lower min_segment")
    if prune:
        paths = _periodic_prune(pos, paths, keep_dangling)
    # an element must be shorter than half the cell, or it would meet its own image
    h = min(float(element_size), 0.5 * float(np.min(box)) * (1.0 - 1e-9))
    return spec_from_paths(
        pos,
        paths,
        names=names,
        material=material,
        element_size=h,
        dimension=2,
        bath=bath,
        element=element,
        element_options=element_options,
        periodic=PeriodicCell(box=box.tolist(), gamma=gamma, origin=lo.tolist()),
    )


def _periodic_crossings(a: np.ndarray, b: np.ndarray, box: np.ndarray, names, tol: float):
    """All intersections of the segments ``a -> b`` with each other's periodic images.

    Returns ``(i, j, n, t, u)``: segment ``i`` meets the copy of segment ``j`` shifted by the
    lattice vector ``n L`` (``n``: (k, 2) integers) at ``a_i + t d_i = a_j + n L + u d_j``.
    Each crossing appears once: ``i < j`` with any ``n``, or ``i = j`` (a filament longer than
    the cell crossing its own image) with ``n > 0`` lexicographically.  Vectorised over blocks
    of rows like :func:`_crossings`.
    """
    nf = len(a)
    d = b - a
    ln = np.linalg.norm(d, axis=1)
    bb_lo, bb_hi = np.minimum(a, b), np.maximum(a, b)
    out = ([], [], [], [], [])
    # fewer rows than in the box: every pair expands into its candidate image shifts
    block = max(1, min(nf, 500_000 // max(nf, 1)))
    for r0 in range(0, nf, block):
        r1 = min(nf, r0 + block)
        ii, jj = np.nonzero(np.arange(r0, r1)[:, None] <= np.arange(nf)[None, :])
        ii += r0
        # the image shifts n whose bounding box overlaps that of i, per axis an integer range
        n_lo = np.ceil((bb_lo[ii] - bb_hi[jj] - tol) / box).astype(np.int64)
        n_hi = np.floor((bb_hi[ii] - bb_lo[jj] + tol) / box).astype(np.int64)
        cnt = np.maximum(n_hi - n_lo + 1, 0)
        tot = cnt[:, 0] * cnt[:, 1]
        pair = np.repeat(np.arange(len(ii)), tot)
        k = np.arange(len(pair)) - np.repeat(np.cumsum(tot) - tot, tot)
        n = np.stack([n_lo[pair, 0] + k // cnt[pair, 1], n_lo[pair, 1] + k % cnt[pair, 1]], 1)
        pi, pj = ii[pair], jj[pair]
        once = (pi != pj) | (n[:, 0] > 0) | ((n[:, 0] == 0) & (n[:, 1] > 0))
        pi, pj, n = pi[once], pj[once], n[once]
        if len(pi) == 0:
            continue

        def label(m, pi=pi, pj=pj, n=n):
            other = "its own image" if pi[m] == pj[m] else f"an image of {names[pj[m]]!r}"
            return f"filament {names[pi[m]]!r} and {other} (shift {n[m].tolist()} cells)"

        qa = a[pj] + n * box
        hit, t, u = _intersect(a[pi], d[pi], ln[pi], qa, d[pj], ln[pj], tol, label)
        for lst, v in zip(out, (pi[hit], pj[hit], n[hit], t, u), strict=True):
            lst.append(v)
    if not out[0]:
        z = np.zeros(0)
        return z.astype(np.int64), z.astype(np.int64), np.zeros((0, 2), np.int64), z, z
    i, j, n, t, u = (np.concatenate(v) for v in out)
    return i, j, n, np.clip(t, 0, 1), np.clip(u, 0, 1)


def _periodic_junction_graph(a, b, names, origin, box, min_segment, tol):
    """Junctions of a periodic cell and, per filament, its ordered vertices (merge rule).

    Like :func:`_junction_graph`, but a junction is a point of the cell, and a filament meets it
    at an image: returns ``pos`` (n_junctions, 2), each wrapped into the cell, and paths
    ``(filament, junctions, images)`` whose vertex ``k`` sits at
    ``pos[junctions[k]] + images[k] * L``, on the filament's unwrapped line.
    """
    nf = len(a)
    d = b - a
    ln = np.linalg.norm(d, axis=1)
    e = d / ln[:, None]
    ci, cj, _, ct, cu = _periodic_crossings(a, b, box, names, tol)
    nc = len(ci)
    ends = np.arange(nf)
    # incidences (filament, arc length, candidate junction): both sides of every crossing,
    # then the two ends of every filament
    inc_fil = np.concatenate([ci, cj, ends, ends])
    inc_s = np.concatenate([ct * ln[ci], cu * ln[cj], np.zeros(nf), ln])
    inc_node = np.concatenate([np.arange(nc), np.arange(nc), nc + ends, nc + nf + ends])
    weight = (inc_node < nc).astype(float)
    P = a[inc_fil] + inc_s[:, None] * e[inc_fil]  # on the filament's own (unwrapped) line
    n_inc = len(P)
    n_nodes = nc + 2 * nf
    rows = np.zeros(0, np.int64)
    cols = np.zeros(0, np.int64)
    for _ in range(n_nodes + 1):  # clusters only grow, so this terminates
        labels = components(n_nodes, rows, cols)
        n_cl = int(labels.max()) + 1
        lab = labels[inc_node]
        # a merged junction is far smaller than the cell: the copies of its points nearest to
        # one reference point of it lie in one frame, where they can be averaged
        ref = np.full(n_cl, n_inc)
        np.minimum.at(ref, lab, np.arange(n_inc))
        Q = P[ref[lab]] + nearest_image(P - P[ref[lab]], box)
        n_x = np.bincount(lab, weight, n_cl)
        n_all = np.bincount(lab, None, n_cl)
        pos = np.empty((n_cl, 2))
        for ax in (0, 1):
            sc = np.bincount(lab, weight * Q[:, ax], n_cl)
            sa = np.bincount(lab, Q[:, ax], n_cl)
            pos[:, ax] = np.where(n_x > 0, sc / np.maximum(n_x, 1), sa / n_all)
        pos = origin + np.mod(pos - origin, box)
        pos = np.where(pos - origin >= box, pos - box, pos)  # np.mod may round up to L
        img = image_index(P - pos[lab], box)
        spread = np.abs(P - pos[lab] - img * box).max(initial=0.0)
        if spread > 0.25 * float(np.min(box)):
            raise ValueError(
                f"merging junctions closer than min_segment = {min_segment} chained over "
                f"{spread:.4g}, a quarter of the cell; lower min_segment"
            )
        # one vertex per (filament, junction, image), ordered by mean arc length
        i0 = img - img.min(axis=0, initial=0)
        span = i0.max(axis=0, initial=0) + 1
        key = ((inc_fil * n_cl + lab) * span[0] + i0[:, 0]) * span[1] + i0[:, 1]
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        ms = np.bincount(inv, inc_s) / np.bincount(inv)
        vf, vl, vi = inc_fil[first], lab[first], img[first]
        order = np.lexsort((ms, vf))
        vf, vl, vi = vf[order], vl[order], vi[order]
        vp = pos[vl] + vi * box
        same = vf[1:] == vf[:-1]
        short = same & (np.linalg.norm(vp[1:] - vp[:-1], axis=1) < min_segment)
        if not np.any(short):
            break
        rep = np.zeros(n_cl, np.int64)
        rep[labels[::-1]] = np.arange(n_nodes)[::-1]
        rows = np.concatenate([rows, rep[vl[:-1][short]]])
        cols = np.concatenate([cols, rep[vl[1:][short]]])
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    stops = np.concatenate([starts[1:], [len(vf)]])
    paths = [
        (int(vf[s]), vl[s:e], vi[s:e]) for s, e in zip(starts, stops, strict=True) if e - s >= 2
    ]
    return pos, paths


def _wrapping(
    n_vertices: int, u: np.ndarray, w: np.ndarray, jump: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """How the connected components of a periodic graph wrap around the cell.

    The graph has ``n_vertices`` vertices (points of the cell) and edges ``u -> w`` that reach
    the copy of ``w`` shifted by ``jump`` cells (``jump``: (n_edges, 2) integers).  Lifting the
    graph into the plane along a spanning forest, a cycle that does not close (a path from a
    vertex to one of its own images) shows that its component connects to its own image.

    Returns
    -------
    labels : ndarray of int (n_vertices,)
        Component of every vertex.
    rank : ndarray of int (n_components,)
        Rank of the lattice of image shifts each component reaches: 0 for a finite cluster, 1
        for a strip that wraps along one direction, 2 for a network that spans the cell in
        both directions (connected to its images in x and in y).
    """
    labels = components(n_vertices, u, w)
    n_lab = int(labels.max()) + 1 if n_vertices else 0
    src = np.concatenate([u, w])
    order = np.argsort(src, kind="stable")
    dst = np.concatenate([w, u])[order].tolist()
    dj = np.concatenate([jump, -jump])[order].tolist()
    ptr = np.searchsorted(src[order], np.arange(n_vertices + 1)).tolist()
    lift = [None] * n_vertices
    for root in range(n_vertices):  # depth-first spanning forest
        if lift[root] is not None:
            continue
        lift[root] = (0, 0)
        stack = [root]
        while stack:
            x = stack.pop()
            mx, my = lift[x]
            for k in range(ptr[x], ptr[x + 1]):
                y = dst[k]
                if lift[y] is None:
                    lift[y] = (mx + dj[k][0], my + dj[k][1])
                    stack.append(y)
    M = np.asarray(lift, np.int64).reshape(n_vertices, 2)
    cyc = M[u] + jump - M[w]  # zero for tree edges and for cycles that close
    comp = labels[u]
    open_ = np.any(cyc != 0, axis=1)
    rank = np.zeros(n_lab, np.int64)
    rank[comp[open_]] = 1
    if np.any(open_):
        c_open, k_first = np.unique(comp[open_], return_index=True)
        c0 = np.zeros((n_lab, 2), np.int64)
        c0[c_open] = cyc[open_][k_first]
        cross = c0[comp, 0] * cyc[:, 1] - c0[comp, 1] * cyc[:, 0]
        rank[comp[cross != 0]] = 2
    return labels, rank


def _periodic_prune(pos, paths, keep_dangling):
    """Keep the component that spans the cell in both directions (module doc)."""
    u = np.concatenate([v[:-1] for _, v, _ in paths])
    w = np.concatenate([v[1:] for _, v, _ in paths])
    jump = np.concatenate([m[1:] - m[:-1] for _, _, m in paths])
    nv = len(pos)
    alive = np.ones(len(u), bool) if keep_dangling else _peel(nv, u, w, np.zeros(nv, bool))
    labels, rank = _wrapping(nv, u[alive], w[alive], jump[alive])
    if not np.any(rank == 2):
        strips = int(np.sum(rank == 1))
        raise ValueError(
            "no cluster of filaments spans the periodic cell in both directions (connects to "
            "its own images in x and in y)"
            + (f"; {strips} strip(s) wrap along one direction only" if strips else "")
            + ", so no network carries load across the whole cell; use more filaments "
            "(higher density), longer filaments or a smaller cell"
        )
    # on a torus at most one component wraps both ways: any other one would cross it
    alive[alive] = rank[labels[u[alive]]] == 2
    return _split_runs(paths, alive)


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
    periodic: PeriodicCell | None = None,
) -> ModelSpec:
    """Filaments through shared vertices, welded wherever two or more of them meet.

    Parameters
    ----------
    pos : ndarray (n_vertices, 2)
        Vertex coordinates [length].
    paths : sequence of (id, vertex indices) or (id, vertex indices, images)
        One filament per path.  The id is a str, or ``int`` (an index into ``names``), or
        ``(int, suffix)``.  Each vertex appears at most once per path (with ``images``: each
        pair of vertex and image).  ``images`` (k, 2) integers (``periodic`` only) put vertex
        ``k`` of the path at ``pos[v] + images[k] * L``, so that the filament is unwrapped;
        all nodes at one vertex index are welded whatever their image.
    periodic : PeriodicCell, optional
        The periodic cell of the model (``L = periodic.box``).
    """
    if dimension not in (2, 3):
        raise ValueError(f"dimension = {dimension}; use 2 or 3")
    filaments = []
    at: dict[int, list[tuple[str, int]]] = {}
    box = None if periodic is None else np.asarray(periodic.lengths[:2], float)
    for key, verts, *images in paths:
        if isinstance(key, tuple):
            fid = f"{names[key[0]]}{key[1]}"
        else:
            fid = names[key] if isinstance(key, int | np.integer) else str(key)
        pts = pos[verts]
        if images:
            if box is None:
                raise ValueError("paths with image vectors need a periodic cell (periodic=...)")
            pts = pts + np.asarray(images[0]) * box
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
        periodic=periodic,
        element_options=dict(element_options or {}),
    )
