r"""Random networks of straight filaments in a periodic cube (3D), crosslinked at close approaches.

:func:`random_network_3d` drops straight filaments with uniformly random centres in a periodic
cell and isotropic orientations (uniform on the sphere), finds every close approach of two
filaments (periodic images included) and crosslinks it, either with a
:class:`~femld.scene.SpringCrosslink` between the two closest points or with a
:class:`~femld.scene.RigidCrosslink` that welds them.  Only the cluster that is connected to its
own periodic images in all three directions is kept.  :func:`from_lines_3d` runs the same
pipeline on user-given straight filaments.  The result is an ordinary periodic
:class:`~femld.scene.ModelSpec` (``model.periodic``, element ``beam3d``, filaments given
unwrapped), so it can be saved with ``Scene(model=spec).to_yaml()`` and compiled with
:meth:`femld.model.Model.from_spec`; :func:`femld.networks.periodic.periodic_modulus` gives its
linear shear modulus.  :func:`network_stats_3d` summarises a network and
:func:`femld.networks.draw.draw_network_3d` draws one.

Units
-----
Lengths are in the units of the filament ``length`` (reduced units: ``length = L = 1``).
``Material.EI`` is [energy x length], ``Material.EA`` [force], the spring stiffness ``k``
[force / length]; the default material is the paper's actin in units of ``kT`` and ``L``
(:data:`femld.networks.mikado.DEFAULT_MATERIAL`).  Densities are per unit volume.

Pipeline
--------
1. **Draw**: centres uniform in the cell, directions ``(sqrt(1 - u^2) cos(phi),
   sqrt(1 - u^2) sin(phi), u)`` with ``u`` uniform in ``[-1, 1]`` and ``phi`` in ``[0, 2 pi)``
   (uniform on the sphere), then the lengths, from ``numpy.random.default_rng(seed)`` in that
   order.  Filaments are not clipped: they are given unwrapped and may extend past the cell.
2. **Close approaches**: every filament is sampled at points at most ``a = max(2 d_c,
   L / 50)`` apart (``d_c``: the capture distance; ``a`` is capped so that ``a + d_c`` stays
   below half the cell).  Filaments shorter than ``min_segment`` take no part.  Two segments
   whose closest points are nearer than ``d_c`` have sample points nearer than ``a + d_c``
   (half a spacing on each filament), so a periodic KD-tree
   (:class:`scipy.spatial.cKDTree` with ``boxsize``) over the sample points yields every
   candidate pair of filaments together with the image vector ``n`` of the second one.  The
   exact closest points of the candidates are then computed, vectorised (clamped
   segment-segment distance).  A filament longer than half the cell can approach its own
   image; such self-contacts are found and crosslinked like any other.
3. **Crosslinks** (the degeneracy rule).  Contacts are taken in order of increasing distance.
   On each filament the contact point becomes a polyline vertex, unless an existing vertex of
   that filament (an end, or an earlier crosslink vertex) lies within ``min_segment`` of it in
   arc length: then the existing vertex is used instead, so that no element is shorter than
   about ``min_segment``.

   * ``crosslink="spring"``: a spring of stiffness ``k`` joins the two vertices; its rest
     length is the reference distance of the (possibly snapped) vertices.  The contact is
     skipped when that distance exceeds ``d_c`` (snapping can lengthen it), is below
     ``1e-9`` times the cell (a spring needs a direction), or the two vertices are already
     joined.  A vertex may carry several springs.
   * ``crosslink="rigid"``: both contact points move to their midpoint (the filaments become
     slightly kinked polylines, each vertex moving by ``d / 2 <= d_c / 2``) and a rigid
     crosslink welds the two vertices, whose positions then coincide modulo the cell.  A
     snapped filament end moves with its vertex.  When one filament's vertex already belongs
     to a crosslink, the other filament joins that crosslink at its position (a junction of
     three or more filaments; the joining vertex moves by up to about ``1.5 d_c +
     min_segment``); when both do, the contact is skipped (it is the same crosslink, or
     merging two placed junctions would move vertices of other filaments again).  A contact
     is also skipped when a vertex would land, after the move, within ``min_segment`` (in
     projection on the filament's line) of another vertex of its filament, or beyond an end.

   Each vertex's arc position is the projection of its point on the filament's original
   line, and vertices are at least ``min_segment`` apart in it: the vertices keep their order
   and no polyline segment is shorter than ``min_segment``.
4. **Percolation**: the crosslinks make a graph of filaments whose edges carry image
   vectors.  Walking a spanning tree of each connected cluster gives every filament an image
   offset; an edge that closes a cycle with a nonzero net offset shows that the cluster is
   connected to its own image.  Only clusters whose such winding vectors span all three
   directions can carry stress in every direction and have no free rigid-body rotation (a
   cluster that winds along one direction only could still rotate about it, which
   :meth:`~femld.model.Model.from_spec` refuses); the largest of them (by contour length) is
   kept and everything else is dropped (:class:`Generation3D` reports what).
5. **Mesh**: each polyline segment gets ``ceil(length / element_size) >= 1`` elements; the
   crosslink node index of vertex ``k`` is ``Filament.vertex_nodes()[k]``.

Mechanics of the crosslinks (``beam3d`` does not model torsion)
-----------------------------------------------------------------
At a rigid crosslink of non-parallel filaments the welded node carries all three rotations,
and each filament's twist there is resisted by the other filament's bending, so a welded
network that percolates has no zero-energy mode.  A spring crosslink with ``k_bend = 0`` is a
central spring, freely hinged at both ends (its end nodes keep only their own filament's
bending rotations): it constrains one distance only.  A straight filament moves rigidly with
five degrees of freedom, so a filament held by fewer than five springs can move at no cost,
and a whole network of central springs needs about ten springs per filament (Maxwell count)
to be rigid.  At the densities of a few crosslinks per filament such a network is floppy:
its linear modulus is zero up to rounding (``periodic_modulus`` returns about ``1e-11`` of
the welded network's value).  The compile accepts it (the mechanisms leave ``K`` singular
only up to rounding, and a zero modulus is this network's result);
:meth:`femld.model.Model.floppy_modes` counts them exactly.  ``k_bend > 0`` makes every
linker a beam that also resists transverse motion and relative rotation of its ends (not
their twist about the linker axis), which makes such a network rigid except for the swivel
of each filament that one linker alone holds; the linker's bending stiffness ``12 k_bend / l^3``
grows fast for short linkers, which conditions the stiffness matrix badly.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..scene import (
    Filament,
    Material,
    ModelSpec,
    PeriodicCell,
    RigidCrosslink,
    SpringCrosslink,
    ThermalBath,
)
from .graph import components
from .mikado import DEFAULT_MATERIAL, _draw_lengths

__all__ = [
    "random_network_3d",
    "from_lines_3d",
    "Generation3D",
    "network_stats_3d",
    "NetworkStats3D",
    "closest_points",
]


# -- public API -----------------------------------------------------------------------------------
class _Lines:
    """``name: value`` lines of a dataclass's fields (what ``print(obj)`` shows)."""

    def lines(self) -> list[str]:
        return [
            f"{k}: {v:.6g}" if isinstance(v, float) else f"{k}: {v}"
            for k, v in asdict(self).items()
        ]

    def __str__(self) -> str:
        return "\n".join(self.lines())


@dataclass(frozen=True)
class Generation3D(_Lines):
    """What the 3D generator found, made and dropped (see :func:`random_network_3d`).

    Attributes
    ----------
    n_drawn : int
        Filaments drawn (or given).
    n_kept, n_dropped : int
        Filaments in the kept percolating cluster, and the others (``n_drawn - n_kept``).
    length_dropped : float
        Contour length of the dropped filaments [length].
    n_contacts : int
        Filament pairs (per image) closer than the capture distance.
    n_crosslinks : int
        Crosslinks in the returned spec.
    n_shared : int
        Contacts that reused an existing vertex on at least one filament (degeneracy rule).
    n_skipped : int
        Contacts that made no crosslink (degeneracy rule, or already connected).
    n_clusters : int
        Connected clusters of filaments before dropping (isolated filaments included).
    n_percolating : int
        Clusters connected to their own images in all three directions.
    """

    n_drawn: int
    n_kept: int
    n_dropped: int
    length_dropped: float
    n_contacts: int
    n_crosslinks: int
    n_shared: int
    n_skipped: int
    n_clusters: int
    n_percolating: int


def random_network_3d(
    n_filaments: int | None = None,
    *,
    density: float | None = None,
    box: float | Sequence[float] = 2.0,
    length: float = 1.0,
    polydispersity: float = 0.0,
    length_distribution: str = "gamma",
    capture_distance: float = 0.05,
    crosslink: str = "rigid",
    k: float = 1e3,
    k_bend: float = 0.0,
    element_size: float | None = None,
    min_segment: float | None = None,
    material: Material = DEFAULT_MATERIAL,
    bath: ThermalBath | None = None,
    seed: int = 0,
    element_options: dict[str, Any] | None = None,
    gamma: float = 0.0,
    origin: Sequence[float] | None = None,
    report: bool = False,
) -> ModelSpec | tuple[ModelSpec, Generation3D]:
    r"""A random 3D network in a periodic cell, crosslinked wherever two filaments pass close.

    The module docstring describes the pipeline (drawing, close approaches, the degeneracy
    rule, percolation).

    Parameters
    ----------
    n_filaments : int, optional
        Number of filaments drawn.
    density : float, optional
        Filaments drawn per unit volume [1/length^3], an alternative to ``n_filaments``:
        ``n = round(density * Lx * Ly * Lz)``.  Without either, ``density = 50 / length^3``:
        with the default capture distance ``0.05 L`` that is about ``50 (pi / 2) 0.05 = 3.9``
        contacts per filament (the excluded volume of two isotropic rods for a contact within
        ``d_c`` is ``(pi / 2) L^2 d_c``), far above connectivity percolation (about one), and
        400 filaments in the default ``2 L`` cube.
    box : float or (Lx, Ly, Lz)
        Cell lengths [length]; a float gives a cube.  Each must be at least twice
        ``element_size`` and four times ``capture_distance``.
    length : float
        Mean filament length ``L`` [length].
    polydispersity : float
        Relative standard deviation of the lengths (0: all equal to ``length``).
    length_distribution : {"gamma", "lognormal"}
        As in :func:`femld.networks.mikado`: mean ``length``, standard deviation
        ``polydispersity * length``.
    capture_distance : float
        Two filaments closer than this are crosslinked at their closest points [length].
    crosslink : {"rigid", "spring"}
        Weld the contact points at their midpoint, or join them by a spring.
    k : float
        Spring stiffness [force / length] (``crosslink="spring"``).
    k_bend : float
        Bending stiffness of each spring linker [energy x length]; 0: freely hinged (see the
        module docstring on the rigidity of spring networks).
    element_size : float, optional
        Largest element length ``h`` [length]; default ``length / 10``.
    min_segment : float, optional
        Vertices closer than this along a filament are shared [length]; default
        ``element_size / 10``.
    material : Material
        Elastic constants of every filament; needs ``EA`` (a periodic model is extensible).
    bath : ThermalBath, optional
        Passed to the model; none by default.
    seed : int
        Seed of the random generator.
    element_options : dict, optional
        Passed to the model (e.g. ``{"frame": "corotational"}``).
    gamma : float
        Lees--Edwards strain of the cell (``model.periodic.gamma``).
    origin : (x0, y0, z0), optional
        Cell corner [length]; default the origin.
    report : bool
        Also return a :class:`Generation3D` (what was found, made and dropped).

    Returns
    -------
    ModelSpec or (ModelSpec, Generation3D)
        Filaments ``f<i>`` (``i``: draw index) of the kept cluster, given unwrapped, and their
        crosslinks; ``model.periodic`` set; no supports or loads.

    Raises
    ------
    ValueError
        If no cluster is connected to its own images in all three directions (too few, too
        short filaments or a too small capture distance), or the arguments are inconsistent.
    """
    lo, size = _as_cell(box, origin)
    _check_positive("length", length)
    volume = float(np.prod(size))
    if n_filaments is not None and density is not None:
        raise ValueError("give n_filaments or density, not both")
    if n_filaments is None:
        density = 50.0 / length**3 if density is None else density
        if not (density > 0 and math.isfinite(density)):
            raise ValueError(f"density = {density}; give a positive number per unit volume")
        n_filaments = round(density * volume)
    if n_filaments < 1:
        raise ValueError(f"n_filaments = {n_filaments}; give at least one filament")
    if polydispersity < 0:
        raise ValueError(f"polydispersity = {polydispersity} must be >= 0 (a relative std)")
    rng = np.random.default_rng(seed)
    centres = lo + rng.random((n_filaments, 3)) * size
    u = 2.0 * rng.random(n_filaments) - 1.0
    phi = 2.0 * np.pi * rng.random(n_filaments)
    s = np.sqrt(1.0 - u**2)
    direction = np.stack([s * np.cos(phi), s * np.sin(phi), u], axis=1)
    lengths = _draw_lengths(rng, n_filaments, length, polydispersity, length_distribution)
    half = 0.5 * lengths[:, None] * direction
    return _network(
        centres - half,
        centres + half,
        [f"f{i}" for i in range(n_filaments)],
        lo,
        size,
        capture_distance=capture_distance,
        crosslink=crosslink,
        k=k,
        k_bend=k_bend,
        element_size=length / 10 if element_size is None else element_size,
        min_segment=min_segment,
        material=material,
        bath=bath,
        element_options=element_options,
        gamma=gamma,
        percolating_only=True,
        report=report,
    )


def from_lines_3d(
    lines: Sequence[Sequence[Sequence[float]]],
    *,
    box: float | Sequence[float],
    capture_distance: float,
    ids: Sequence[str] | None = None,
    crosslink: str = "rigid",
    k: float = 1e3,
    k_bend: float = 0.0,
    element_size: float | None = None,
    min_segment: float | None = None,
    material: Material = DEFAULT_MATERIAL,
    bath: ThermalBath | None = None,
    element_options: dict[str, Any] | None = None,
    gamma: float = 0.0,
    origin: Sequence[float] | None = None,
    percolating_only: bool = True,
    report: bool = False,
) -> ModelSpec | tuple[ModelSpec, Generation3D]:
    """A periodic 3D network from user-given straight filaments, by the pipeline of
    :func:`random_network_3d`.

    Parameters
    ----------
    lines : sequence of ((x0, y0, z0), (x1, y1, z1))
        Straight filaments, unwrapped [length]; they may extend past the cell.
    box, capture_distance, crosslink, k, k_bend, material, bath, element_options, gamma, origin
        As in :func:`random_network_3d`.
    ids : sequence of str, optional
        Filament ids; default ``f0, f1, ...``.
    element_size : float, optional
        Largest element length [length]; default a tenth of the mean line length.
    min_segment : float, optional
        Vertex sharing distance [length]; default ``element_size / 10``.
    percolating_only : bool
        Keep only the largest cluster connected to its own images in all three directions
        (the default, which a model compile needs); ``False`` keeps every filament, which
        suits statistics and drawings of small hand-made cases that do not percolate.
    report : bool
        Also return a :class:`Generation3D`.
    """
    arr = np.asarray(lines, float)
    if arr.ndim != 3 or arr.shape[1:] != (2, 3):
        raise ValueError(f"lines must be ((x0, y0, z0), (x1, y1, z1)) pairs; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("line coordinates must be finite numbers")
    names = [f"f{i}" for i in range(len(arr))] if ids is None else [str(i) for i in ids]
    if len(names) != len(arr) or len(set(names)) != len(names):
        raise ValueError("ids must give one unique id per line")
    lo, size = _as_cell(box, origin)
    ln = np.linalg.norm(arr[:, 1] - arr[:, 0], axis=1)
    if np.any(ln <= 1e-9 * size.max()):
        raise ValueError(f"line {names[int(np.argmin(ln))]!r} has zero length")
    return _network(
        arr[:, 0],
        arr[:, 1],
        names,
        lo,
        size,
        capture_distance=capture_distance,
        crosslink=crosslink,
        k=k,
        k_bend=k_bend,
        element_size=float(ln.mean()) / 10 if element_size is None else element_size,
        min_segment=min_segment,
        material=material,
        bath=bath,
        element_options=element_options,
        gamma=gamma,
        percolating_only=percolating_only,
        report=report,
    )


def closest_points(a0, a1, b0, b1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segments ``a0 -> a1`` and ``b0 -> b1``, vectorised over rows.

    Parameters
    ----------
    a0, a1, b0, b1 : ndarray (n, 3)
        Segment ends [length]; no segment may have zero length.

    Returns
    -------
    s, t : ndarray (n,)
        Parameters in ``[0, 1]`` of the closest points ``a0 + s (a1 - a0)`` and
        ``b0 + t (b1 - b0)``.  For parallel segments one of the closest pairs is returned.
    dist : ndarray (n,)
        Their distance [length].
    """
    d1 = np.asarray(a1, float) - a0
    d2 = np.asarray(b1, float) - b0
    r = np.asarray(a0, float) - b0
    aa = np.einsum("ij,ij->i", d1, d1)
    ee = np.einsum("ij,ij->i", d2, d2)
    ff = np.einsum("ij,ij->i", d2, r)
    cc = np.einsum("ij,ij->i", d1, r)
    bb = np.einsum("ij,ij->i", d1, d2)
    den = aa * ee - bb**2
    # (near-)parallel: any s is a closest point of the infinite lines; s = 0 then clamps
    par = den <= 1e-12 * aa * ee
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(par, 0.0, np.clip((bb * ff - cc * ee) / np.where(par, 1.0, den), 0.0, 1.0))
    t = (bb * s + ff) / ee
    low, high = t < 0.0, t > 1.0
    s = np.where(
        low, np.clip(-cc / aa, 0.0, 1.0), np.where(high, np.clip((bb - cc) / aa, 0.0, 1.0), s)
    )
    t = np.clip(t, 0.0, 1.0)
    dist = np.linalg.norm(a0 + s[:, None] * d1 - b0 - t[:, None] * d2, axis=1)
    return s, t, dist


@dataclass(frozen=True)
class NetworkStats3D(_Lines):
    """Size, connectivity and density of a periodic 3D network spec (:func:`network_stats_3d`).

    Attributes
    ----------
    n_filaments, n_crosslinks, n_springs, n_welds, n_elements : int
        Counts in the spec (crosslinks of each kind; filament elements only).
    n_nodes : int
        Mesh nodes after welding (what the compiled model has).
    volume : float
        Cell volume ``Lx Ly Lz`` [length^3].
    total_length : float
        Summed filament contour length [length].
    length_density : float
        ``rho = total_length / volume`` [1 / length^2].
    mesh_size : float
        ``xi = sqrt(3 / rho)`` [length]: the spacing of a simple cubic lattice of straight
        filaments of the same length density (three families of lines ``xi`` apart, each
        contributing ``1 / xi^2`` to ``rho``).  Other conventions differ by an O(1) factor,
        e.g. ``xi = 1 / sqrt(rho)``.
    crosslinks_per_filament : float
        Mean number of crosslink attachments on a filament: the sum over crosslinks of the
        filaments they attach to (2 for a binary crosslink), divided by ``n_filaments``.
    connectivity : float
        Mean coordination ``z`` of a crosslink: the number of filament arms that meet there
        (2 for a filament passing through, 1 for a filament ending there), summed over the
        crosslink's nodes (both ends of a spring), averaged over the crosslinks; ``z = 4``
        for two filaments that cross.  ``nan`` without crosslinks.
    mean_crosslink_spacing : float
        ``l_c``: mean arc length between consecutive crosslinked nodes along a filament
        [length] (``nan`` without two crosslinks on one filament).
    mean_segment_length : float
        Mean length of the polyline segments between consecutive vertices [length].
    min_element_length : float
        Shortest filament element [length].
    """

    n_filaments: int
    n_crosslinks: int
    n_springs: int
    n_welds: int
    n_elements: int
    n_nodes: int
    volume: float
    total_length: float
    length_density: float
    mesh_size: float
    crosslinks_per_filament: float
    connectivity: float
    mean_crosslink_spacing: float
    mean_segment_length: float
    min_element_length: float


def network_stats_3d(spec: ModelSpec) -> NetworkStats3D:
    """Statistics of a periodic 3D network spec (see :class:`NetworkStats3D` for the definitions).

    Works from the spec alone (no compile), so it also takes networks that do not compile.
    Without ``model.periodic`` the volume is that of the bounding box of the filament points.
    """
    fil = list(spec.filaments)
    if not fil:
        raise ValueError("the spec has no filaments")
    index = {f.id: k for k, f in enumerate(fil)}
    n_loc = [f.total_elements + 1 for f in fil]
    offset = np.concatenate([[0], np.cumsum(n_loc)])

    def node(fid, at) -> int:
        kk = index[fid]
        j = 0 if at == "start" else n_loc[kk] - 1 if at == "end" else int(at)
        return int(offset[kk] + j)

    rows, cols = [], []
    xl_nodes: set[int] = set()
    arms, attach = [], 0
    for c in spec.crosslinks:
        ids = [node(f, at) for f, at in c.nodes]
        xl_nodes.update(ids)
        if c.type == "rigid":
            rows += ids[1:]
            cols += ids[:-1]
        attach += len({f for f, _ in c.nodes})
        ends = {(node(f, "start"), node(f, "end")) for f, _ in c.nodes}
        is_end = {e for pair in ends for e in pair}
        arms.append(sum(1 if n in is_end else 2 for n in set(ids)))
    n_total = int(offset[-1])
    n_nodes = n_total - _n_merged(n_total, rows, cols)
    spacing, seg, el = [], [], []
    for kk, f in enumerate(fil):
        s = [0.0]
        for ln, c in zip(f.segment_lengths(), f.segment_counts(), strict=True):
            s += list(s[-1] + ln * np.arange(1, c + 1) / c)
            el.append(ln / c)
        seg += f.segment_lengths()
        local = [j for j in range(n_loc[kk]) if offset[kk] + j in xl_nodes]
        spacing += [s[b] - s[a] for a, b in zip(local[:-1], local[1:], strict=False)]
    if spec.periodic is not None:
        volume = float(np.prod(spec.periodic.lengths))
    else:
        pts = np.concatenate([np.asarray(f.points, float) for f in fil])
        volume = float(np.prod(np.ptp(pts, axis=0)))
    total = float(np.sum(seg))
    rho = total / volume if volume > 0 else math.nan
    return NetworkStats3D(
        n_filaments=len(fil),
        n_crosslinks=len(spec.crosslinks),
        n_springs=sum(c.type == "spring" for c in spec.crosslinks),
        n_welds=sum(c.type == "rigid" for c in spec.crosslinks),
        n_elements=sum(f.total_elements for f in fil),
        n_nodes=n_nodes,
        volume=volume,
        total_length=total,
        length_density=rho,
        mesh_size=math.sqrt(3.0 / rho) if rho > 0 else math.nan,
        crosslinks_per_filament=attach / len(fil),
        connectivity=float(np.mean(arms)) if arms else math.nan,
        mean_crosslink_spacing=float(np.mean(spacing)) if spacing else math.nan,
        mean_segment_length=float(np.mean(seg)),
        min_element_length=float(np.min(el)),
    )


# -- pipeline -------------------------------------------------------------------------------------
def _check_positive(name: str, v: float) -> None:
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} = {v}; give a positive number")


def _as_cell(box, origin) -> tuple[np.ndarray, np.ndarray]:
    b = np.atleast_1d(np.asarray(box, float))
    if b.size == 1:
        b = np.repeat(b, 3)
    if b.shape != (3,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise ValueError(f"box = {box}; give a positive cube edge or three positive lengths")
    o = np.zeros(3) if origin is None else np.asarray(origin, float)
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin = {origin}; give three finite coordinates")
    return o, b


def _candidates(a, b, lo, size, cut, usable):
    """Filament pairs ``(i, j, n)`` whose closest distance may be below ``cut``; only
    filaments flagged ``usable`` take part.

    ``n`` is the image vector: filament ``j`` shifted by ``-n L`` passes near filament ``i``.
    Rows are unique, with ``i < j``, or ``i == j`` and ``n`` lexicographically positive
    (a filament near its own image).
    """
    from scipy.spatial import cKDTree

    ln = np.linalg.norm(b - a, axis=1)
    # the search radius spacing + cut stays below half the cell, so that the nearest image
    # of two sample points is the one that matters (cut < L / 4 is checked by the caller)
    spacing = min(max(2.0 * cut, float(ln.mean()) / 50.0), 0.45 * float(size.min()) - cut)
    counts = np.maximum(1, np.ceil(ln / spacing).astype(np.int64)) + 1
    owner = np.repeat(np.arange(len(a)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    t = (np.arange(counts.sum()) - np.repeat(first, counts)) / np.repeat(counts - 1, counts)
    pts = a[owner] + t[:, None] * (b - a)[owner]
    wrapped = np.mod(pts - lo, size)
    wrapped[wrapped >= size] = 0.0  # np.mod can round up to the period itself
    tree = cKDTree(wrapped, boxsize=size)
    # sample points are at most `spacing` apart, so closest points nearer than `cut` have
    # sample points nearer than spacing + cut (half a spacing on each filament)
    pairs = tree.query_pairs(spacing + cut, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 5), np.int64)
    p, q = pairs[:, 0], pairs[:, 1]
    i, j = owner[p], owner[q]
    n = np.rint((pts[q] - pts[p]) / size).astype(np.int64)
    keep = ((i != j) | np.any(n != 0, axis=1)) & usable[i] & usable[j]
    i, j, n = i[keep], j[keep], n[keep]
    # canonical orientation of each pair: i <= j, and n > 0 (lexicographically) when i == j
    swap = (i > j) | ((i == j) & _lex_negative(n))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    n = np.where(swap[:, None], -n, n)
    return np.unique(np.column_stack([i, j, n]), axis=0)


def _lex_negative(n: np.ndarray) -> np.ndarray:
    first = np.argmax(n != 0, axis=1)
    return n[np.arange(len(n)), first] < 0


class _Filament:
    """Vertices of one filament during crosslinking, in arc-length order.

    Each vertex has an arc position ``s`` along the original straight line (the projection of
    its point; a moved end may project slightly outside ``[0, L]``), a point ``pos`` in the
    filament's own unwrapped frame, the junction it belongs to (rigid crosslinks; ``None``
    otherwise) and the image vector ``o`` of that junction's position (the vertex sits at
    ``P_J + o L``).
    """

    __slots__ = ("a", "t", "L", "s", "pos", "junction", "image")

    def __init__(self, a, b):
        self.a = a
        self.L = float(np.linalg.norm(b - a))
        self.t = (b - a) / self.L if self.L > 0 else np.zeros(3)
        self.s = [0.0, self.L]
        self.pos = [a.copy(), b.copy()]
        self.junction: list[int | None] = [None, None]
        self.image: list[np.ndarray | None] = [None, None]

    def near(self, s: float, tol: float) -> int | None:
        """Index of the vertex nearest arc position ``s`` if it lies within ``tol``."""
        k = bisect.bisect_left(self.s, s)
        best, dist = None, tol
        for m in (k - 1, k):
            if 0 <= m < len(self.s) and abs(self.s[m] - s) <= dist:
                best, dist = m, abs(self.s[m] - s)
        return best

    def point(self, s: float) -> np.ndarray:
        return self.a + s * self.t

    def insert(self, s: float, p, junction=None, image=None) -> None:
        k = bisect.bisect_left(self.s, s)
        self.s.insert(k, s)
        self.pos.insert(k, np.asarray(p, float))
        self.junction.insert(k, junction)
        self.image.insert(k, image)


def _network(
    p0,
    p1,
    names,
    lo,
    size,
    *,
    capture_distance,
    crosslink,
    k,
    k_bend,
    element_size,
    min_segment,
    material,
    bath,
    element_options,
    gamma,
    percolating_only,
    report,
):
    if material.EA is None:
        raise ValueError(
            "a periodic network needs an extensible material: give material.EA "
            "(e.g. Material(EI=100, EA=1e6))"
        )
    if crosslink not in ("rigid", "spring"):
        raise ValueError(f"crosslink = {crosslink!r}; use 'rigid' or 'spring'")
    _check_positive("capture_distance", capture_distance)
    _check_positive("element_size", element_size)
    if crosslink == "spring":
        _check_positive("k", k)
    min_segment = element_size / 10 if min_segment is None else min_segment
    _check_positive("min_segment", min_segment)
    if min_segment >= element_size:
        raise ValueError(
            f"min_segment = {min_segment} must be smaller than element_size = {element_size}"
        )
    if np.any(size < 2.0 * element_size):
        raise ValueError(
            f"box {size.tolist()} is smaller than twice element_size = {element_size}: an "
            "element would meet its own image; enlarge the box or lower element_size"
        )
    if np.any(size <= 4.0 * capture_distance):
        raise ValueError(
            f"capture_distance = {capture_distance} must be below a quarter of the box "
            f"{size.tolist()} (a crosslink must join nearest images)"
        )
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    nf = len(a)
    # a filament shorter than min_segment cannot take a crosslink vertex apart from its ends
    usable = np.linalg.norm(b - a, axis=1) > min_segment
    cand = _candidates(a, b, lo, size, capture_distance, usable)
    ci, cj, cn = cand[:, 0], cand[:, 1], cand[:, 2:]
    s, t, dist = closest_points(a[ci], b[ci], a[cj] - cn * size, b[cj] - cn * size)
    hit = dist < capture_distance
    ci, cj, cn, s, t, dist = ci[hit], cj[hit], cn[hit], s[hit], t[hit], dist[hit]
    # increasing distance; the stable sort keeps the (i, j, n) order of ties (reproducible)
    order = np.argsort(dist, kind="stable")
    fils = [_Filament(a[m], b[m]) for m in range(nf)]
    contacts = [(int(ci[c]), int(cj[c]), cn[c], float(s[c]), float(t[c])) for c in order]
    if crosslink == "spring":
        links, edges, n_shared, n_skipped = _springs(
            fils, contacts, size, capture_distance, min_segment
        )
    else:
        links, edges, n_shared, n_skipped = _welds(fils, contacts, size, min_segment)
    labels, n_cl, rank = _clusters(nf, edges)
    lengths = np.array([F.L for F in fils])
    per_cl = np.bincount(labels, lengths, n_cl)
    percolating = rank >= 3
    if percolating_only:
        if not np.any(percolating):
            raise ValueError(
                f"no cluster of the {nf} filaments is connected to its own periodic images in "
                "all three directions, so the network carries no stress and a model would have "
                "free rigid-body modes; use more filaments (higher density), longer filaments "
                "or a larger capture_distance"
            )
        best = int(np.argmax(np.where(percolating, per_cl, -1.0)))
        kept = labels == best
    else:
        kept = np.ones(nf, bool)
    filaments, fid_vertices = {}, {}
    for m in np.flatnonzero(kept):
        F = fils[m]
        f = Filament(
            id=names[m],
            points=[p.tolist() for p in F.pos],
            element_size=element_size,
            material=material,
        )
        filaments[m] = f
        fid_vertices[m] = f.vertex_nodes()
    crosslinks = []
    if crosslink == "spring":
        for i, si, j, sj in links:
            if kept[i]:
                ni = fid_vertices[i][fils[i].s.index(si)]
                nj = fid_vertices[j][fils[j].s.index(sj)]
                crosslinks.append(
                    SpringCrosslink(
                        type="spring",
                        nodes=[(names[i], ni), (names[j], nj)],
                        k=k,
                        k_bend=k_bend,
                    )
                )
    else:
        at: dict[int, list[tuple[str, int]]] = {}
        for m in np.flatnonzero(kept):
            for v, J in enumerate(fils[m].junction):
                if J is not None:
                    at.setdefault(J, []).append((names[m], fid_vertices[m][v]))
        crosslinks = [RigidCrosslink(type="rigid", nodes=at[J]) for J in sorted(at)]
    spec = ModelSpec(
        dimension=3,
        element="beam3d",
        bath=bath,
        filaments=list(filaments.values()),
        crosslinks=crosslinks,
        periodic=PeriodicCell(box=size.tolist(), gamma=gamma, origin=lo.tolist()),
        element_options=dict(element_options or {}),
    )
    if not report:
        return spec
    return spec, Generation3D(
        n_drawn=nf,
        n_kept=int(kept.sum()),
        n_dropped=int(nf - kept.sum()),
        length_dropped=float(lengths[~kept].sum()),
        n_contacts=len(order),
        n_crosslinks=len(crosslinks),
        n_shared=n_shared,
        n_skipped=n_skipped,
        n_clusters=n_cl,
        n_percolating=int(percolating.sum()),
    )


def _springs(fils, contacts, size, capture, min_segment):
    """Spring crosslinks at the contacts (module docstring, step 3).

    Returns the links ``(i, s_i, j, s_j)`` (filaments and arc positions of the two ends), the
    filament graph's edges ``(i, j, n)``, and the counts of shared and skipped contacts.
    """
    tiny = 1e-9 * float(size.max())
    links: dict[tuple, tuple[int, float, int, float]] = {}
    edges = []
    n_shared = n_skipped = 0
    for i, j, n, s, t in contacts:
        fi, fj = fils[i], fils[j]
        si, sj = s * fi.L, t * fj.L
        vi, vj = fi.near(si, min_segment), fj.near(sj, min_segment)
        si = fi.s[vi] if vi is not None else si
        sj = fj.s[vj] if vj is not None else sj
        pi, pj = fi.point(si), fj.point(sj)
        d = float(np.linalg.norm(pj - n * size - pi))
        key = (i, si, j, sj, tuple(int(v) for v in n))
        if not (tiny < d <= capture) or key in links or (i == j and vi is not None and vi == vj):
            n_skipped += 1
            continue
        n_shared += (vi is not None) or (vj is not None)
        if vi is None:
            fi.insert(si, pi)
        if vj is None:
            fj.insert(sj, pj)
        links[key] = (i, si, j, sj)
        edges.append((i, j, key[-1]))
    return list(links.values()), edges, n_shared, n_skipped


def _welds(fils, contacts, size, min_segment):
    """Rigid crosslinks at the contacts, moving the contact points to their midpoint (module
    docstring, step 3).

    Returns the junction positions, the filament graph's edges ``(u, v, n)`` and the counts of
    shared and skipped contacts; the junction of every vertex is stored on the filaments.
    """
    jpos: list[np.ndarray] = []
    jmem: list[list[tuple[int, np.ndarray]]] = []  # (filament, image vector) per junction
    edges = []
    n_shared = n_skipped = 0
    for i, j, n, s, t in contacts:
        fi, fj = fils[i], fils[j]
        vi, vj = fi.near(s * fi.L, min_segment), fj.near(t * fj.L, min_segment)
        Ji = fi.junction[vi] if vi is not None else None
        Jj = fj.junction[vj] if vj is not None else None
        if Ji is not None and Jj is not None:
            n_skipped += 1  # already on one junction, or two placed junctions: not merged
            continue
        # a snapped vertex without a junction is a filament end (every interior vertex of a
        # welded network is on a junction): the end itself moves onto the junction
        end_i = (0 if vi == 0 else -1) if vi is not None else None
        end_j = (0 if vj == 0 else -1) if vj is not None else None
        if Ji is None and Jj is None:
            pi = fi.pos[vi] if vi is not None else fi.point(s * fi.L)
            pj = fj.pos[vj] if vj is not None else fj.point(t * fj.L)
            J = None
            P = 0.5 * (pi + pj - n * size)  # in i's frame; j's frame is i's shifted by n L
            members = [(i, end_i, np.zeros(3, np.int64)), (j, end_j, n.copy())]
        elif Ji is not None:  # j joins i's junction, its vertex moving onto it
            J, P = Ji, jpos[Ji]
            members = [(j, end_j, fi.image[vi] + n)]
        else:
            J, P = Jj, jpos[Jj]
            members = [(i, end_i, fj.image[vj] - n)]
        plan = []
        for f, end, o in members:
            F = fils[f]
            q = P + o * size
            sq = float((q - F.a) @ F.t)  # arc position of the moved vertex (its projection)
            if end is None:
                # a new interior vertex: at least min_segment from every vertex, between the ends
                ok = F.near(sq, min_segment) is None and F.s[0] < sq < F.s[-1]
            else:
                # a moved end keeps at least min_segment to its neighbour, on its own side
                nb = F.s[1] if end == 0 else F.s[-2]
                ok = (nb - sq if end == 0 else sq - nb) >= min_segment
            dup = J is not None and any(m == f and np.array_equal(oo, o) for m, oo in jmem[J])
            if not ok or dup:
                break
            plan.append((f, end, o, sq, q))
        else:
            if (
                len(plan) == 2
                and plan[0][0] == plan[1][0]
                and abs(plan[0][3] - plan[1][3]) < min_segment
            ):
                plan = []  # a self-contact whose two vertices would coincide
        if len(plan) != len(members):
            n_skipped += 1
            continue
        if J is None:
            J = len(jpos)
            jpos.append(P)
            jmem.append([])
        n_shared += (vi is not None) or (vj is not None)
        for f, end, o, sq, q in plan:
            F = fils[f]
            if end is not None:
                F.s[end], F.pos[end], F.junction[end], F.image[end] = sq, q, J, o
            else:
                F.insert(sq, q, J, o)
            if jmem[J]:
                f0, o0 = jmem[J][0]
                edges.append((f0, f, tuple(int(v) for v in o - o0)))
            jmem[J].append((f, o))
    return jpos, edges, n_shared, n_skipped


def _clusters(nf: int, edges):
    """Cluster label of each filament, the number of clusters and each cluster's winding rank.

    ``edges`` are ``(u, v, n)``: filament ``v``'s frame is ``u``'s shifted by ``n`` cells.  A
    breadth-first spanning tree gives every filament an image offset; the net offset around
    each cycle (``O_u + n - O_v`` of a non-tree edge) is a winding vector of the cluster.
    """
    adj: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(nf)]
    for u, v, n in edges:
        nv = np.asarray(n, np.int64)
        adj[u].append((v, nv))
        adj[v].append((u, -nv))
    label = np.full(nf, -1, np.int64)
    O = np.zeros((nf, 3), np.int64)
    windings: list[list[np.ndarray]] = []
    for root in range(nf):
        if label[root] >= 0:
            continue
        lab = len(windings)
        windings.append([])
        label[root] = lab
        queue = [root]
        while queue:
            u = queue.pop()
            for v, n in adj[u]:
                if label[v] < 0:
                    label[v] = lab
                    O[v] = O[u] + n
                    queue.append(v)
                else:
                    w = O[u] + n - O[v]
                    if np.any(w):
                        windings[lab].append(w)
    rank = np.array(
        [np.linalg.matrix_rank(np.asarray(w, float)) if w else 0 for w in windings], np.int64
    )
    return label, len(windings), rank


def _n_merged(n: int, rows, cols) -> int:
    """How many of ``n`` nodes disappear when the given node pairs are welded."""
    if not rows:
        return 0
    return n - int(components(n, rows, cols).max()) - 1
