"""The compile pipeline: a :class:`~femld.scene.ModelSpec` becomes the arrays of a Model.

:func:`compile_fields` runs named stages, each a short function that reads and extends one
:class:`Draft`, in this order:

1. :func:`_check_element` -- the element class and the path (linear or extensible);
2. :func:`_mesh_filaments` -- nodes and elements of every filament (reference coordinates);
3. :func:`_check_cell` -- what a periodic cell and crosslinks need of the path and the box;
4. :func:`_spring_linkers` -- spring crosslinks as two-node elements after the filaments;
5. :func:`_weld_rigid` -- rigid crosslinks merge coinciding nodes (union-find);
6. :func:`_image_offsets` -- each element end's reference point and its periodic image;
7. :func:`_element_batch` -- the one element batch, the DOF map of each element;
8. :func:`_node_bases` -- which directions of each node block are free (before supports);
9. :func:`_supports` -- supports and prescribed displacements (elimination, ``x0``);
10. :func:`_shear_and_pinning` -- the shear protocol's edges, a periodic cell's pinned nodes
    and the constant element offsets;
11. :func:`_dof_map` -- the map ``P`` from free DOFs to the full vector, the fast axial set;
12. :func:`_matrices_and_loads` -- the constant ``K``, ``C`` and loads;
13. :func:`_active_terms` -- the list of physics terms the model simulates.

Every stage raises :class:`~femld.errors.ModelError` with the field and the fix when the scene
cannot be compiled.  The module sits below :mod:`femld.model`: it builds plain arrays and
geometry records, and the Model wraps them (``Model.from_spec``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csg

from . import registry
from .errors import ModelError
from .periodic import PeriodicGeometry, image_index, nearest_image
from .scene import ModelSpec

__all__ = ["FilamentMesh", "ShearGeometry", "mesh_nodes", "compile_fields", "assemble"]


@dataclass(frozen=True)
class FilamentMesh:
    """Nodes and elements of one filament inside the model."""

    id: str
    nodes: np.ndarray  # global node indices along the filament, (n_el + 1,)
    elements: np.ndarray  # global element indices, (n_el,)
    arclength: np.ndarray  # reference arc length of each node, (n_el + 1,)
    straight: bool

    @property
    def length(self) -> float:
        return float(self.arclength[-1])

    @property
    def mid_index(self) -> int:
        """Local index of the node nearest the middle of the filament (by arc length)."""
        return int(np.argmin(np.abs(self.arclength - 0.5 * self.length)))


def mesh_nodes(fil) -> np.ndarray:
    """Reference node coordinates of a :class:`~femld.scene.Filament` before welding:
    every polyline vertex, with ``fil.segment_counts()`` equal elements on each segment."""
    pts = np.asarray(fil.points, float)
    xs = [pts[:1]]
    for i, c in enumerate(fil.segment_counts()):
        s = np.linspace(0.0, 1.0, c + 1)[1:, None]
        xs.append(pts[i] + s * (pts[i + 1] - pts[i]))
    return np.concatenate(xs)


@dataclass(frozen=True)
class ShearGeometry:
    """Where the simple-shear protocol acts (see :class:`femld.scene.SimpleShear`).

    Attributes
    ----------
    bottom, top : ndarray of int
        Global node indices clamped at ``y = y_bottom`` and attached to the plate at ``y_top``.
    y_bottom, height : float
        Bottom edge and ``H = y_top - y_bottom``.
    width : float
        Horizontal extent of the node set (the plate length in 2D).
    gamma, delta : float
        Applied strain and plate displacement ``delta = gamma * H`` along x.
    """

    bottom: np.ndarray
    top: np.ndarray
    y_bottom: float
    height: float
    width: float
    gamma: float
    delta: float
    start: str


@dataclass(eq=False)
class Draft:
    """The model under construction: what the stages have built so far (see the module
    docstring for the order).  Arrays follow the Model's conventions: ``X`` (n_nodes, dim)
    reference coordinates, ``element_nodes`` (n_el, 2), ``x0``/``fixed_*`` per full DOF/node."""

    spec: ModelSpec
    ecls: type = None
    linear: bool = False
    # mesh
    X: np.ndarray = None
    element_nodes: np.ndarray = None
    meshes: list = field(default_factory=list)
    owner: list = field(default_factory=list)
    EI: list = field(default_factory=list)
    EA: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    fil_ends: np.ndarray = None  # pre-weld node pairs of the filament elements
    n_fil_el: int = 0
    n_el: int = 0
    box: np.ndarray | None = None
    # spring linkers (pre-weld node pairs, reference ends, where the far end is seen)
    lk_nodes: list = field(default_factory=list)
    lk_X1: list = field(default_factory=list)
    lk_X2: list = field(default_factory=list)
    lk_seen: list = field(default_factory=list)
    X_pre: np.ndarray = None
    # element batch
    Xe: np.ndarray = None
    end_image: np.ndarray = None
    static_off: np.ndarray = None
    elements: object = None
    linker: np.ndarray = None
    is_linker: np.ndarray = None
    dofmap: np.ndarray = None
    # node bases and constraints
    normals: np.ndarray = None
    m_adj: dict = field(default_factory=dict)
    node_trans: list = field(default_factory=list)
    node_rot: list = field(default_factory=list)
    x0: np.ndarray = None
    fixed_t: np.ndarray = None
    fixed_r: np.ndarray = None
    shear: ShearGeometry | None = None
    geo: PeriodicGeometry | None = None
    offset: np.ndarray | None = None
    P: sp.csr_matrix = None
    axial: list = field(default_factory=list)
    # constant matrices, loads and terms
    K_full: sp.csr_matrix = None
    C_full: sp.csr_matrix = None
    f_full: np.ndarray = None
    terms: list = field(default_factory=list)

    @property
    def nd(self) -> int:
        return self.ecls.node_dofs

    @property
    def dim(self) -> int:
        return self.spec.dimension

    @property
    def n_nodes(self) -> int:
        return len(self.X)

    @property
    def by_id(self) -> dict:
        return {m.id: m for m in self.meshes}


def compile_fields(spec: ModelSpec) -> dict:
    """Run the stages on ``spec`` and return the keyword arguments of the Model."""
    d = Draft(spec)
    for stage in STAGES:
        stage(d)
    return {
        "spec": spec,
        "elements": d.elements,
        "X": d.X,
        "filaments": tuple(d.meshes),
        "element_nodes": d.element_nodes,
        "dofmap": d.dofmap,
        "P": d.P,
        "x0": d.x0,
        "K_full": d.K_full,
        "C_full": d.C_full,
        "f_full": d.f_full,
        "terms": tuple(d.terms),
        "dof_owner": tuple(d.owner),
        "axial_dofs": np.asarray(d.axial, dtype=np.int64),
        "shear": d.shear,
        "periodic": d.geo,
        "element_offset": d.offset,
        "linker_elements": d.linker,
    }


# -- stages ------------------------------------------------------------------------------------
def _check_element(d: Draft) -> None:
    spec = d.spec
    d.ecls = ecls = registry.elements.get(spec.element)
    if ecls.dimension != spec.dimension:
        raise ModelError(
            f"model.element {spec.element!r} is a {ecls.dimension}D element but "
            f"model.dimension is {spec.dimension}; pick a {spec.dimension}D element "
            f"(known: {', '.join(registry.elements.names())})"
        )
    has_ea = [f.material.EA is not None for f in spec.filaments]
    if any(has_ea) and not all(has_ea):
        raise ModelError(
            "model.filaments: some filaments give material.EA and some do not; a model is "
            "either extensible (all give EA) or linear and inextensible (none does)"
        )
    d.linear = not any(has_ea)


def _mesh_filaments(d: Draft) -> None:
    spec = d.spec
    # optional material fields that every filament gives reach the element as arrays
    d.extra = {
        key: []
        for key in d.ecls.material_fields
        if all(getattr(f.material, key, None) is not None for f in spec.filaments)
    }
    coords, conn = [], []
    n_nodes = 0
    for fi, fil in enumerate(spec.filaments):
        Xf = mesh_nodes(fil)
        tang = np.diff(Xf, axis=0)
        tang /= np.linalg.norm(tang, axis=1)[:, None]
        straight = bool(np.all(np.abs(1.0 - tang @ tang[0]) < 1e-9))
        if d.linear and not straight:
            raise ModelError(
                f"model.filaments[{fi}] ({fil.id!r}) is kinked, but without material.EA the "
                "model is inextensible and small-deflection, which needs straight "
                "filaments; give material.EA or straighten the polyline"
            )
        k = len(Xf)
        nodes = np.arange(n_nodes, n_nodes + k)
        arclen = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Xf, axis=0), axis=1))])
        d.meshes.append(
            FilamentMesh(fil.id, nodes, np.arange(d.n_el, d.n_el + k - 1), arclen, straight)
        )
        coords.append(Xf)
        conn.append(np.stack([nodes[:-1], nodes[1:]], axis=1))
        d.EI.append(np.full(k - 1, fil.material.EI))
        d.EA.append(np.full(k - 1, fil.material.EA or 0.0))
        for key in d.extra:
            d.extra[key].append(np.full(k - 1, getattr(fil.material, key) or 0.0))
        d.owner += [(fi, j) for j in range(k)]
        n_nodes += k
        d.n_el += k - 1
    d.X = np.concatenate(coords)
    d.element_nodes = np.concatenate(conn)
    d.fil_ends = np.concatenate(conn)
    d.n_fil_el = d.n_el
    pc = spec.periodic
    d.box = None if pc is None else np.asarray(pc.lengths, float)


def _check_cell(d: Draft) -> None:
    spec, pc, box = d.spec, d.spec.periodic, d.box
    if pc is not None and pc.rigid_modes == "brownian":
        xi_ax = spec.bath.xi_axial if spec.bath is not None else 0.0
        if xi_ax == 0.0:
            raise ModelError(
                "model.periodic.rigid_modes: brownian leaves the rigid motions to the "
                "drag, but without bath.xi_axial the axial DOFs have none (they are "
                "condensed as fast, and a free sliding or turning motion makes that "
                "condensation singular); give bath.xi_axial > 0 or rigid_modes: pinned"
            )
    if pc is not None and d.linear:
        raise ModelError(
            "model.periodic needs material.EA: the images of a periodic cell are joined "
            "through crosslinks and sheared along x, which the inextensible small-"
            "deflection (linear) path cannot represent; give material.EA"
        )
    if spec.crosslinks and d.linear:
        raise ModelError(
            "model.crosslinks join filaments, which needs material.EA: at a junction the "
            "axial direction of one filament is transverse for another, so an "
            "inextensible small-deflection (linear) model is not defined there"
        )
    if box is not None:
        X, en = d.X, d.element_nodes
        longest = float(np.linalg.norm(X[en[:, 1]] - X[en[:, 0]], axis=1).max())
        if np.any(box < 2.0 * longest):
            raise ModelError(
                f"periodic.box {box.tolist()} is smaller than twice the longest element "
                f"({longest:.4g}): an element would meet its own image; enlarge the box or "
                "refine the filaments (more elements per segment)"
            )


def _spring_linkers(d: Draft) -> None:
    """Spring crosslinks become two-node linker elements (axial stiffness ``k l0``, bending
    stiffness ``k_bend``, no drag), appended after the filament elements."""
    X, box, by_id0 = d.X, d.box, d.by_id
    scale = max(float(np.ptp(X, axis=0).max()), 1.0)
    for ci, c in enumerate(d.spec.crosslinks):
        if c.type != "spring":
            continue
        (fa, aa), (fb, ab) = c.nodes
        a = int(by_id0[fa].nodes[node_index(aa, by_id0[fa])])
        b = int(by_id0[fb].nodes[node_index(ab, by_id0[fb])])
        dx = X[b] - X[a]
        if box is not None:
            dx = nearest_image(dx, box)
        dist = float(np.linalg.norm(dx))
        if dist <= 1e-9 * scale:
            raise ModelError(
                f"model.crosslinks[{ci}] (spring) joins nodes at the same position "
                f"{X[a].tolist()}: a spring needs a direction; use type: rigid to weld "
                "coinciding nodes, or move one end"
            )
        l0 = dist if c.rest_length is None else float(c.rest_length)
        d.lk_nodes.append((a, b))
        d.lk_X1.append(X[a])
        d.lk_X2.append(X[a] + dx / dist * l0)
        d.lk_seen.append(X[a] + dx)  # where the linker sees its far node (nearest image)
        d.EI.append(np.array([c.k_bend]))
        d.EA.append(np.array([c.k * l0]))
        for key in d.extra:
            d.extra[key].append(np.zeros(1))
        d.n_el += 1
    if d.lk_nodes:
        d.element_nodes = np.concatenate([d.element_nodes, np.asarray(d.lk_nodes, np.int64)])


def _weld_rigid(d: Draft) -> None:
    d.X_pre = d.X
    if any(c.type == "rigid" for c in d.spec.crosslinks):
        d.X, d.element_nodes, d.meshes, d.owner = _weld(
            d.spec, d.X, d.element_nodes, d.meshes, d.owner, d.box
        )


def _image_offsets(d: Draft) -> None:
    """Each element end's reference point: the filament's own (unwrapped) vertex, or the
    linker's ends; the node it refers to sits at ``X_N + n L`` (``n`` its image vector), and
    ``seen`` is where the element sees its nodes (the linker's far end: the nearest image)."""
    X, X_pre, box, en = d.X, d.X_pre, d.box, d.element_nodes
    Xe = X_pre[d.fil_ends]
    seen = Xe
    if d.lk_nodes:
        lk_a = np.asarray(d.lk_nodes)[:, 0]
        Xe = np.concatenate([Xe, np.stack([d.lk_X1, d.lk_X2], axis=1)])
        seen = np.concatenate([seen, np.stack([X_pre[lk_a], np.asarray(d.lk_seen)], axis=1)])
    elif box is None:  # plain welds: elements start at the welded nodes
        Xe = seen = X[en]
    if box is not None:
        end_image = image_index(seen - X[en], box)
        static_off = X[en] + end_image * box - Xe
    else:
        end_image = np.zeros(Xe.shape, np.int64)
        static_off = X[en] - Xe
    static_off[np.abs(static_off) < 1e-13 * max(1.0, float(np.abs(X).max()))] = 0.0
    d.Xe, d.end_image, d.static_off = Xe, end_image, static_off


def _element_batch(d: Draft) -> None:
    try:
        d.elements = elements = d.ecls(
            d.Xe[:, 0],
            d.Xe[:, 1],
            np.concatenate(d.EI),
            None if d.linear else np.concatenate(d.EA),
            d.spec.element_options,
            material={key: np.concatenate(v) for key, v in d.extra.items()},
        )
    except ValueError as e:
        raise ModelError(str(e)) from None
    n_el = d.n_el
    d.linker = np.arange(d.n_fil_el, n_el, dtype=np.int64)
    d.is_linker = np.zeros(n_el, bool)
    d.is_linker[d.linker] = True
    if len(d.linker):
        try:
            elements.set_central(d.is_linker)
        except NotImplementedError as e:
            raise ModelError(
                f"model.crosslinks: spring crosslinks need an element with a central-"
                f"spring form ({e}); use beam2d or beam3d, or rigid crosslinks"
            ) from None
    nd = d.nd
    d.dofmap = (d.element_nodes[:, :, None] * nd + np.arange(nd)).reshape(n_el, 2 * nd)


def _node_bases(d: Draft) -> None:
    """Which directions of each node block are free.  Translations: the transverse directions
    on the linear path, all of them otherwise.  Rotations: the span of the adjacent elements'
    bending rotations (torsion is not modelled, so a rotation no element resists is eliminated
    rather than left as a zero-drag, zero-energy mode)."""
    elements, is_linker, dim = d.elements, d.is_linker, d.dim
    d.normals = normals = elements.transverse_directions()  # (n_el, dim-1, dim)
    brot = elements.bending_rotation_directions()  # (n_el, k, n_rot)
    # a linker adds no translation directions (its nodes are filament nodes, whose drag
    # defines slow and fast directions) and rotations only when it resists bending
    m_adj: dict[int, list[int]] = {}
    r_adj: dict[int, list[int]] = {}
    for e, (a, b) in enumerate(d.element_nodes):
        for nn in (int(a), int(b)):
            if not is_linker[e]:
                m_adj.setdefault(nn, []).append(e)
            if not is_linker[e] or elements.EI[e] > 0.0:
                r_adj.setdefault(nn, []).append(e)
    d.m_adj = m_adj
    d.node_trans = [[] for _ in range(d.n_nodes)]
    d.node_rot = [[] for _ in range(d.n_nodes)]
    for m in d.meshes:
        for j, node in enumerate(m.nodes):
            adj = [m.elements[k] for k in (j - 1, j) if 0 <= k < len(m.elements)]
            if d.linear:
                d.node_trans[node] = [normals[adj[-1], a] for a in range(dim - 1)]
            else:  # a welded node sees the elements of every filament that meets there
                d.node_trans[node] = _axial_first(normals, m_adj[node])
            # a welded node carries the rotations of every element that meets there
            d.node_rot[node] = _rotation_basis(brot, elements.tangent, r_adj[node])


def _supports(d: Draft) -> None:
    """Supports by elimination: ``fixed_t``/``fixed_r`` mark the node blocks, ``x0`` carries
    the prescribed displacements.  A node takes one support (repeats of the same are kept
    once, e.g. one per filament at a weld)."""
    spec, X = d.spec, d.X
    d.x0 = np.zeros(d.n_nodes * d.nd)
    d.fixed_t = np.zeros(d.n_nodes, bool)
    d.fixed_r = np.zeros(d.n_nodes, bool)
    if d.box is not None:
        pc = spec.periodic
        origin = np.asarray(pc.origin_point, float)
        d.geo = PeriodicGeometry(d.box, origin, float(pc.gamma), d.end_image, d.static_off, None)
    by_id = d.by_id
    supported: dict[int, int] = {}
    for si, s in enumerate(spec.supports):
        m = by_id[s.filament]
        node = int(m.nodes[node_index(s.at, m)])
        if d.geo is not None and d.geo.on_face(X[node : node + 1], 1e-9)[0]:
            raise ModelError(
                f"model.supports[{si}] ({s.type}) acts on node {s.at} of {s.filament!r} at "
                f"{X[node].tolist()}, on a face of the periodic cell, where the filament "
                "continues into the image cell; a periodic network needs no supports (its "
                "translation is fixed at one node): remove it or support an interior node"
            )
        if node in supported:
            o = spec.supports[supported[node]]
            if o.model_dump(exclude={"filament", "at"}) == s.model_dump(exclude={"filament", "at"}):
                continue
            where = (
                f"node {node_index(s.at, m)} of {s.filament!r}"
                if o.filament == s.filament
                else f"one node (node {o.at} of {o.filament!r} is welded to node {s.at} of "
                f"{s.filament!r})"
            )
            raise ModelError(
                f"model.supports[{supported[node]}] ({o.type}) and model.supports[{si}] "
                f"({s.type}) both act on {where}, with different constraints; a node takes "
                "one support: keep one (a clamp fixes displacement and rotation, a hinge the "
                "displacement only, a prescribed support sets the displacement)"
            )
        supported[node] = si
        d.fixed_t[node] = True
        if s.type == "clamp":
            d.fixed_r[node] = True
        if s.type == "prescribed":
            _prescribe(d, si, s, m, node)


def _prescribe(d: Draft, si: int, s, m: FilamentMesh, node: int) -> None:
    """A prescribed support's displacement (and 2D rotation) into ``x0``."""
    nd, trans, rots = d.nd, list(d.ecls.translation_dofs), list(d.ecls.rotation_dofs)
    disp = np.asarray(s.displacement, float)
    if d.linear:
        t = d.elements.tangent[m.elements[min(node_index(s.at, m), len(m.elements) - 1)]]
        if abs(disp @ t) > 1e-12 * max(1.0, np.linalg.norm(disp)):
            raise ModelError(
                f"model.supports[{si}]: prescribed displacement {s.displacement} has "
                "an axial component, but the filament is inextensible (no "
                "material.EA); give material.EA or a purely transverse displacement"
            )
    d.x0[node * nd + np.array(trans)] = disp
    if s.rotation is not None:
        if d.dim != 2:
            raise ModelError(
                f"model.supports[{si}]: a scalar rotation is defined for 2D nodes only"
            )
        d.fixed_r[node] = True
        d.x0[node * nd + rots[0]] = s.rotation


def _shear_and_pinning(d: Draft) -> None:
    """The simple-shear edges (bottom clamped, top on the plate), a periodic cell's affine
    ``x0`` and one pinned node per connected part (unless its rigid modes are Brownian), and
    the constant element offsets (image shifts, spring pre-stretch)."""
    spec, nd, n_el = d.spec, d.nd, d.n_el
    tx = d.ecls.translation_dofs[0]
    if spec.shear is not None:
        d.shear = sh = _shear_geometry(spec, d.X, d.fixed_t)
        d.fixed_t[sh.bottom] = True
        d.fixed_r[sh.bottom] = True
        d.fixed_t[sh.top] = True
        if spec.shear.plate == "clamp":
            d.fixed_r[sh.top] = True
        d.x0[sh.top * nd + tx] = sh.delta
    geo = d.geo
    if geo is not None:
        # the state is the non-affine displacement: x0 carries gamma (y - y0) e_x
        d.x0[np.arange(d.n_nodes) * nd + tx] += geo.affine(d.X)[:, 0]
        pinned = []
        en = d.element_nodes
        g = sp.coo_matrix((np.ones(n_el), (en[:, 0], en[:, 1])), shape=(d.n_nodes, d.n_nodes))
        _, labels = csg.connected_components(g, directed=False)
        brownian = spec.periodic.rigid_modes == "brownian"
        for lab in [] if brownian else np.unique(labels):
            members = np.flatnonzero(labels == lab)
            if not np.any(d.fixed_t[members]):
                d.fixed_t[members[0]] = True
                pinned.append(int(members[0]))
        d.geo = geo = PeriodicGeometry(
            d.box, geo.origin, geo.gamma, d.end_image, d.static_off, np.asarray(pinned, np.int64)
        )
    if geo is not None or np.any(d.static_off):
        shift = geo.end_shift() if geo is not None else d.static_off
        offset = np.zeros((n_el, 2, nd))
        offset[:, :, list(d.ecls.translation_dofs)] = shift
        d.offset = offset.reshape(n_el, 2 * nd)


def _dof_map(d: Draft) -> None:
    """``P`` (n_full, n_red): one orthonormal column per free direction of each node, in node
    order, translations before rotations; ``axial`` lists the free directions that no adjacent
    element resists transversally (the fast set of an extensible model)."""
    nd, dim, normals = d.nd, d.dim, d.normals
    trans, rots = list(d.ecls.translation_dofs), list(d.ecls.rotation_dofs)
    rows, cols, vals = [], [], []
    n_red = 0
    for node in range(d.n_nodes):
        if not d.fixed_t[node]:
            for v in d.node_trans[node]:
                adj_normals = normals[d.m_adj[node]].reshape(-1, dim)
                if not d.linear and np.all(np.abs(adj_normals @ v) < 1e-12):
                    d.axial.append(n_red)
                for a, comp in zip(trans, v, strict=True):
                    if comp != 0.0:
                        rows.append(node * nd + a)
                        cols.append(n_red)
                        vals.append(comp)
                n_red += 1
        if not d.fixed_r[node]:
            for v in d.node_rot[node]:
                for a, comp in zip(rots, v, strict=True):
                    if comp != 0.0:
                        rows.append(node * nd + a)
                        cols.append(n_red)
                        vals.append(comp)
                n_red += 1
    d.P = sp.csr_matrix((vals, (rows, cols)), shape=(d.n_nodes * nd, n_red))
    if n_red == 0:
        raise ModelError("model.supports fix every DOF: nothing is left to simulate")


def _matrices_and_loads(d: Draft) -> None:
    """The reference stiffness and the consistent friction (linkers carry no drag), summed
    over elements, and the external loads in full DOFs."""
    spec, elements, nd, dim = d.spec, d.elements, d.nd, d.dim
    trans, rots = list(d.ecls.translation_dofs), list(d.ecls.rotation_dofs)
    bath = spec.bath
    xi = bath.xi if bath else spec.drag
    xi_ax = bath.xi_axial if bath else 0.0
    n_full = d.n_nodes * nd
    Ke = elements.bending_stiffness() + elements.axial_stiffness()
    Ce = elements.friction(xi, xi_ax)
    Ce[d.is_linker] = 0.0
    d.K_full = assemble(Ke, d.dofmap, n_full)
    d.C_full = assemble(Ce, d.dofmap, n_full)
    d.f_full = f_full = np.zeros(n_full)
    by_id = d.by_id
    for ld in spec.loads:
        m = by_id[ld.filament]
        if ld.type == "distributed":
            fe = elements.distributed_load(np.asarray(ld.q, float))[m.elements]
            np.add.at(f_full, d.dofmap[m.elements].ravel(), fe.ravel())
            continue
        node = int(m.nodes[node_index(ld.at, m)])
        f_full[node * nd + np.array(trans)] += np.asarray(ld.force, float)
        if ld.moment is not None:
            if dim != 2:
                raise ModelError(
                    f"model.loads: point load on {ld.filament!r} gives a scalar moment, "
                    "which is defined for 2D models only; drop it in 3D"
                )
            f_full[node * nd + rots[0]] += ld.moment


def _active_terms(d: Draft) -> None:
    """The physics terms the model simulates, as ``femld validate`` lists them."""
    spec, linear, bath = d.spec, d.linear, d.spec.bath
    xi_ax = bath.xi_axial if bath else 0.0
    terms = d.terms = ["bending"]
    corot = spec.element_options.get("frame", "fixed") == "corotational"
    if not linear:
        terms.append(
            "stretching, co-rotational frame (large rotations)"
            if corot
            else "stretching (von Karman strain)"
        )
    if bath is not None:
        terms.append(f"thermal noise ({bath.noise})")
        if not linear and xi_ax > 0:
            terms.append("axial drag")
        elif not linear:
            terms.append("fast axial equilibrium (xi_axial = 0)")
    if spec.loads:
        terms.append("external loads")
    n_rigid = sum(c.type == "rigid" for c in spec.crosslinks)
    if n_rigid:
        terms.append(f"rigid crosslinks ({n_rigid})")
    if len(d.linker):
        terms.append(f"spring crosslinks ({len(d.linker)})")
    if d.shear is not None:
        terms.append(f"simple shear (gamma = {d.shear.gamma:g})")
    geo = d.geo
    if geo is not None:
        terms.append(
            f"periodic cell {'x'.join(f'{v:g}' for v in d.box)} (Lees-Edwards, "
            f"gamma = {geo.gamma:g}"
            + (", Brownian rigid modes)" if spec.periodic.rigid_modes == "brownian" else ")")
        )
    if np.any(d.x0 != 0.0) and geo is None:
        terms.append("prescribed displacements")


#: the stages in order (each reads what the ones before it built)
STAGES = (
    _check_element,
    _mesh_filaments,
    _check_cell,
    _spring_linkers,
    _weld_rigid,
    _image_offsets,
    _element_batch,
    _node_bases,
    _supports,
    _shear_and_pinning,
    _dof_map,
    _matrices_and_loads,
    _active_terms,
)


# -- helpers -----------------------------------------------------------------------------------
def node_index(at, mesh: FilamentMesh) -> int:
    """Local node index of a scene position ``at`` ("start", "end" or an index)."""
    if at == "start":
        return 0
    if at == "end":
        return len(mesh.nodes) - 1
    return int(at)


def assemble(Ke: np.ndarray, dofmap: np.ndarray, n: int) -> sp.csr_matrix:
    """Sum element matrices (n_el, k, k) into a sparse (n, n) matrix with precomputed indices."""
    k = dofmap.shape[1]
    rows = np.repeat(dofmap, k, axis=1).ravel()
    cols = np.tile(dofmap, (1, k)).ravel()
    return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))


def null_space(A: np.ndarray, rcond: float) -> np.ndarray:
    """Orthonormal null space of a tall-or-wide ``A`` with a thin SVD (memory O(rows x cols))."""
    if A.size == 0:
        return np.eye(A.shape[1])
    _, sv, Vt = np.linalg.svd(A, full_matrices=False)
    # absolute floor: the callers' entries are O(1), and an all-zero A has a full null space
    tol = rcond * max(sv[0] if len(sv) else 0.0, 1.0)
    rank = int(np.sum(sv > tol))
    if Vt.shape[0] < A.shape[1]:  # wide matrix: complete the basis
        _, _, Vt = np.linalg.svd(A, full_matrices=True)
    return Vt[rank:].T.conj()


def _span(vectors: np.ndarray, tol: float = 1e-9) -> list[np.ndarray]:
    """Orthonormal basis of the rows of ``vectors``; coordinate axes when the span is full."""
    _, sv, Vt = np.linalg.svd(vectors)
    rank = int(np.sum(sv > tol * sv[0]))
    if rank == vectors.shape[1]:
        return list(np.eye(rank))
    if rank == 1:
        return [vectors[0] / np.linalg.norm(vectors[0])]
    return list(Vt[:rank])


def _rotation_basis(brot: np.ndarray, tangents: np.ndarray, adj: list[int]) -> list[np.ndarray]:
    """Orthonormal rotation basis of a node: the span of the adjacent elements' rotation
    directions.  When they span every rotation (elements that resist torsion) on a straight
    run (all adjacent tangents parallel), the common tangent comes first: it is the twist,
    which carries no drag, so it must be a DOF of its own (``Model.frictionless_dofs``)."""
    basis = _span(np.concatenate([brot[e] for e in adj]))
    if len(basis) < brot.shape[-1] or brot.shape[-1] != tangents.shape[-1]:
        return basis
    t = tangents[adj]
    if not np.all(np.abs(np.abs(t @ t[0]) - 1.0) < 1e-9) or np.abs(t[0]).max() > 1.0 - 1e-12:
        return basis  # a kink (no drag-free rotation) or a coordinate axis (already in basis)
    return [t[0], *null_space(t[:1], 1e-12).T]


def _axial_first(normals: np.ndarray, adj: list[int]) -> list[np.ndarray]:
    """Orthonormal translation basis of a node: directions with no transverse component in
    any adjacent element (pure axial motion) first, then the rest."""
    dim = normals.shape[-1]
    Nn = normals[adj].reshape(-1, dim)
    _, sv, Vt = np.linalg.svd(Nn, full_matrices=True)
    rank = int(np.sum(sv > 1e-9))
    axial = list(Vt[rank:])
    rest = list(Vt[:rank])
    basis = axial + rest
    # keep clean coordinate axes where they are the answer (readable DOF names)
    return [np.where(np.abs(v) < 1e-14, 0.0, v) for v in basis]


def _weld(spec, X, element_nodes, meshes, owner, box=None):
    """Merge rigidly crosslinked nodes into one node each (union-find), renumber compactly.

    In a periodic cell (``box``) nodes that coincide modulo the cell are welded."""
    parent = np.arange(len(X))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    by_id = {m.id: m for m in meshes}
    scale = max(np.ptp(X, axis=0).max(), 1.0)
    for ci, c in enumerate(spec.crosslinks):
        if c.type != "rigid":
            continue
        idx = [int(by_id[f].nodes[node_index(at, by_id[f])]) for f, at in c.nodes]
        for a in idx[1:]:
            d = X[a] - X[idx[0]]
            if box is not None:
                d = nearest_image(d, box)
            if np.linalg.norm(d) > 1e-9 * scale:
                raise ModelError(
                    f"model.crosslinks[{ci}] joins nodes at different positions "
                    f"{X[idx[0]].tolist()} and {X[a].tolist()}; a rigid crosslink welds nodes "
                    "that coincide"
                    + (" modulo the periodic cell" if box is not None else "")
                    + " (put a polyline vertex at the crossing, or use type: spring)"
                )
            ra, rb = find(a), find(idx[0])
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(a) for a in range(len(X))])
    keep, new_index = np.unique(roots, return_inverse=True)
    meshes = [
        FilamentMesh(m.id, new_index[m.nodes], m.elements, m.arclength, m.straight) for m in meshes
    ]
    owner = [owner[k] for k in keep]
    return X[keep], new_index[element_nodes], meshes, owner


def _shear_geometry(spec, X: np.ndarray, fixed_t: np.ndarray) -> ShearGeometry:
    sh = spec.shear
    y = X[:, 1]
    yb = float(y.min()) if sh.bottom is None else float(sh.bottom)
    yt = float(y.max()) if sh.top is None else float(sh.top)
    H = yt - yb
    if not H > 0:
        raise ModelError(
            "model.shear: all nodes lie at the same height, so there is no bottom and top edge; "
            "give a network that spans a height, or set shear.bottom and shear.top"
        )
    tol = sh.tolerance * H
    bottom = np.flatnonzero(np.abs(y - yb) <= tol)
    top = np.flatnonzero(np.abs(y - yt) <= tol)
    for name, nodes, at in (("bottom", bottom, yb), ("top", top, yt)):
        if len(nodes) == 0:
            raise ModelError(
                f"model.shear: no node lies on the {name} edge y = {at:g} (within "
                f"{tol:.3g}), so the network is sheared without supports there; cut the "
                f"filaments at the box edge or set shear.{name} to a height that carries nodes"
            )
        clash = nodes[fixed_t[nodes]]
        if len(clash):
            raise ModelError(
                f"model.shear: node(s) at {X[clash[0]].tolist()} on the {name} edge also carry a "
                "model.supports entry; the shear protocol supports its edges itself, remove "
                "those supports"
            )
    return ShearGeometry(
        bottom=bottom,
        top=top,
        y_bottom=yb,
        height=H,
        width=float(np.ptp(X[:, 0])),
        gamma=float(sh.gamma),
        delta=float(sh.gamma * H),
        start=sh.start,
    )
