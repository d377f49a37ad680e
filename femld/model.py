"""Compiled model: DOF map, element batch, constraints by elimination, active physics terms.

``Model.from_spec(scene.model)`` (or ``scene.compile()``) turns a declarative scene into arrays:

* nodes and their reference coordinates, one element batch of the scene's element type;
* the **full** DOF vector ``x`` (``node_dofs`` per node, global frame) and the **reduced**
  vector ``q`` of free DOFs, related by ``x = P q + x0``.  Supports and prescribed displacements
  are imposed by elimination (columns of ``P`` removed, values in ``x0``), never by penalty
  numbers.  On the linear path (no ``EA``) the axial direction of each node is eliminated too:
  the filament is inextensible and only transverse deflection and rotation remain, as in
  Eqs. 2-11;
* the constant reduced matrices ``K`` (reference stiffness), ``C`` (consistent friction), the
  load vector ``f`` and the list of active physics terms.

The model is immutable: integrators read it, nobody writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from . import registry
from .errors import ModelError
from .periodic import PeriodicGeometry, image_index, nearest_image
from .scene import ModelSpec, register_compiler

__all__ = ["Model", "ModelError", "FilamentMesh", "ShearGeometry", "mesh_nodes"]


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


@dataclass(frozen=True, eq=False)
class Model:
    """A compiled scene.  Build with :meth:`from_spec`; all arrays are read-only by convention.

    Attributes
    ----------
    spec : ModelSpec
    elements : ElementBatch
    X : ndarray (n_nodes, dim)
        Reference node coordinates.
    P : scipy.sparse.csr_matrix (n_full, n_red)
        Map from free DOFs to the full DOF vector, ``x = P q + x0``.
    x0 : ndarray (n_full,)
        Prescribed part of the displacement.
    K, C : scipy.sparse.csc_matrix (n_red, n_red)
        Reference stiffness (tangent at the undeformed state) and consistent friction matrix.
    f : ndarray (n_red,)
        External loads in reduced coordinates (zeros when the scene has none).
    """

    spec: ModelSpec
    elements: object
    X: np.ndarray
    filaments: tuple[FilamentMesh, ...]
    element_nodes: np.ndarray
    dofmap: np.ndarray
    P: sp.csr_matrix
    x0: np.ndarray
    K_full: sp.csr_matrix
    C_full: sp.csr_matrix
    f_full: np.ndarray
    terms: tuple[str, ...]
    dof_owner: tuple[tuple[int, int], ...] = field(repr=False)
    #: reduced DOFs that move only along element axes (no transverse drag): the fast set
    axial_dofs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    #: the simple-shear protocol's boundary node sets, when the scene asks for shear
    shear: ShearGeometry | None = None
    #: the periodic cell (Lees-Edwards images), when the scene gives ``model.periodic``
    periodic: PeriodicGeometry | None = None
    #: constant translation added to each element's gathered DOFs (n_el, 2 nd): image offsets
    #: of a periodic cell and spring pre-stretch; None when there is none
    element_offset: np.ndarray | None = field(default=None, repr=False)
    #: elements that are spring crosslinks (appended after the filament elements)
    linker_elements: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def from_spec(cls, spec: ModelSpec) -> Model:
        ecls = registry.elements.get(spec.element)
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
        linear = not any(has_ea)
        nd = ecls.node_dofs
        dim = spec.dimension

        coords: list[np.ndarray] = []
        meshes: list[FilamentMesh] = []
        conn: list[np.ndarray] = []
        EI: list[np.ndarray] = []
        EA: list[np.ndarray] = []
        n_nodes = 0
        n_el = 0
        owner: list[tuple[int, int]] = []
        # optional material fields that every filament gives reach the element as arrays
        extra: dict[str, list[np.ndarray]] = {
            key: []
            for key in ecls.material_fields
            if all(getattr(f.material, key, None) is not None for f in spec.filaments)
        }
        for fi, fil in enumerate(spec.filaments):
            Xf = mesh_nodes(fil)
            tang = np.diff(Xf, axis=0)
            tang /= np.linalg.norm(tang, axis=1)[:, None]
            straight = bool(np.all(np.abs(1.0 - tang @ tang[0]) < 1e-9))
            if linear and not straight:
                raise ModelError(
                    f"model.filaments[{fi}] ({fil.id!r}) is kinked, but without material.EA the "
                    "model is inextensible and small-deflection, which needs straight "
                    "filaments; give material.EA or straighten the polyline"
                )
            k = len(Xf)
            nodes = np.arange(n_nodes, n_nodes + k)
            arclen = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Xf, axis=0), axis=1))])
            meshes.append(
                FilamentMesh(fil.id, nodes, np.arange(n_el, n_el + k - 1), arclen, straight)
            )
            coords.append(Xf)
            conn.append(np.stack([nodes[:-1], nodes[1:]], axis=1))
            EI.append(np.full(k - 1, fil.material.EI))
            EA.append(np.full(k - 1, fil.material.EA or 0.0))
            for key in extra:
                extra[key].append(np.full(k - 1, getattr(fil.material, key) or 0.0))
            owner += [(fi, j) for j in range(k)]
            n_nodes += k
            n_el += k - 1
        X = np.concatenate(coords)
        element_nodes = np.concatenate(conn)
        pc = spec.periodic
        box = None if pc is None else np.asarray(pc.lengths, float)
        if pc is not None and pc.rigid_modes == "brownian":
            xi_ax = spec.bath.xi_axial if spec.bath is not None else 0.0
            if xi_ax == 0.0:
                raise ModelError(
                    "model.periodic.rigid_modes: brownian leaves the rigid motions to the "
                    "drag, but without bath.xi_axial the axial DOFs have none (they are "
                    "condensed as fast, and a free sliding or turning motion makes that "
                    "condensation singular); give bath.xi_axial > 0 or rigid_modes: pinned"
                )
        if pc is not None and linear:
            raise ModelError(
                "model.periodic needs material.EA: the images of a periodic cell are joined "
                "through crosslinks and sheared along x, which the inextensible small-"
                "deflection (linear) path cannot represent; give material.EA"
            )
        if spec.crosslinks and linear:
            raise ModelError(
                "model.crosslinks join filaments, which needs material.EA: at a junction the "
                "axial direction of one filament is transverse for another, so an "
                "inextensible small-deflection (linear) model is not defined there"
            )
        if box is not None:
            longest = float(
                np.linalg.norm(X[element_nodes[:, 1]] - X[element_nodes[:, 0]], axis=1).max()
            )
            if np.any(box < 2.0 * longest):
                raise ModelError(
                    f"periodic.box {box.tolist()} is smaller than twice the longest element "
                    f"({longest:.4g}): an element would meet its own image; enlarge the box or "
                    "refine the filaments (more elements per segment)"
                )
        # spring crosslinks become two-node linker elements (axial stiffness k l0, bending
        # stiffness k_bend, no drag), appended after the filament elements
        n_fil_el = n_el
        fil_ends = np.concatenate(conn)  # pre-weld node pairs of the filament elements
        lk_nodes, lk_X1, lk_X2, lk_seen = [], [], [], []
        by_id0 = {m.id: m for m in meshes}
        scale = max(float(np.ptp(X, axis=0).max()), 1.0)
        for ci, c in enumerate(spec.crosslinks):
            if c.type != "spring":
                continue
            (fa, aa), (fb, ab) = c.nodes
            a = int(by_id0[fa].nodes[_node_index(aa, by_id0[fa])])
            b = int(by_id0[fb].nodes[_node_index(ab, by_id0[fb])])
            d = X[b] - X[a]
            if box is not None:
                d = nearest_image(d, box)
            dist = float(np.linalg.norm(d))
            if dist <= 1e-9 * scale:
                raise ModelError(
                    f"model.crosslinks[{ci}] (spring) joins nodes at the same position "
                    f"{X[a].tolist()}: a spring needs a direction; use type: rigid to weld "
                    "coinciding nodes, or move one end"
                )
            l0 = dist if c.rest_length is None else float(c.rest_length)
            lk_nodes.append((a, b))
            lk_X1.append(X[a])
            lk_X2.append(X[a] + d / dist * l0)
            lk_seen.append(X[a] + d)  # where the linker sees its far node (nearest image)
            EI.append(np.array([c.k_bend]))
            EA.append(np.array([c.k * l0]))
            for key in extra:
                extra[key].append(np.zeros(1))
            n_el += 1
        if lk_nodes:
            element_nodes = np.concatenate([element_nodes, np.asarray(lk_nodes, np.int64)])
        X_pre = X
        if any(c.type == "rigid" for c in spec.crosslinks):
            X, element_nodes, meshes, owner = _weld(spec, X, element_nodes, meshes, owner, box)
            n_nodes = len(X)
        # each element end's reference point: the filament's own (unwrapped) vertex, or the
        # linker's ends; the node it refers to sits at X_N + n L (n: its image vector)
        # and ``seen`` where it sees its nodes (the linker's far end: the nearest image)
        Xe = X_pre[fil_ends]
        seen = Xe
        if lk_nodes:
            lk_a = np.asarray(lk_nodes)[:, 0]
            Xe = np.concatenate([Xe, np.stack([lk_X1, lk_X2], axis=1)])
            seen = np.concatenate([seen, np.stack([X_pre[lk_a], np.asarray(lk_seen)], axis=1)])
        elif box is None:  # plain welds: elements start at the welded nodes
            Xe = seen = X[element_nodes]
        if box is not None:
            end_image = image_index(seen - X[element_nodes], box)
            static_off = X[element_nodes] + end_image * box - Xe
        else:
            end_image = np.zeros(Xe.shape, np.int64)
            static_off = X[element_nodes] - Xe
        static_off[np.abs(static_off) < 1e-13 * max(1.0, float(np.abs(X).max()))] = 0.0
        try:
            elements = ecls(
                Xe[:, 0],
                Xe[:, 1],
                np.concatenate(EI),
                None if linear else np.concatenate(EA),
                spec.element_options,
                material={key: np.concatenate(v) for key, v in extra.items()},
            )
        except ValueError as e:
            raise ModelError(str(e)) from None
        linker = np.arange(n_fil_el, n_el, dtype=np.int64)
        is_linker = np.zeros(n_el, bool)
        is_linker[linker] = True
        if len(linker):
            try:
                elements.set_central(is_linker)
            except NotImplementedError as e:
                raise ModelError(
                    f"model.crosslinks: spring crosslinks need an element with a central-"
                    f"spring form ({e}); use beam2d or beam3d, or rigid crosslinks"
                ) from None
        dofmap = (element_nodes[:, :, None] * nd + np.arange(nd)).reshape(n_el, 2 * nd)
        n_full = n_nodes * nd

        # Node bases: which directions of each node block are free.  Translations: the
        # transverse directions on the linear path, all of them otherwise.  Rotations: the span
        # of the adjacent elements' bending rotations (torsion is not modelled, so a rotation
        # no element resists is eliminated rather than left as a zero-drag, zero-energy mode).
        trans = list(ecls.translation_dofs)
        rots = list(ecls.rotation_dofs)
        normals = elements.transverse_directions()  # (n_el, dim-1, dim)
        brot = elements.bending_rotation_directions()  # (n_el, k, n_rot)
        # a linker adds no translation directions (its nodes are filament nodes, whose drag
        # defines slow and fast directions) and rotations only when it resists bending
        m_adj: dict[int, list[int]] = {}
        r_adj: dict[int, list[int]] = {}
        for e, (a, b) in enumerate(element_nodes):
            for nn in (int(a), int(b)):
                if not is_linker[e]:
                    m_adj.setdefault(nn, []).append(e)
                if not is_linker[e] or elements.EI[e] > 0.0:
                    r_adj.setdefault(nn, []).append(e)
        node_trans: list[list[np.ndarray]] = [[] for _ in range(n_nodes)]
        node_rot: list[list[np.ndarray]] = [[] for _ in range(n_nodes)]
        for m in meshes:
            for j, node in enumerate(m.nodes):
                adj = [m.elements[k] for k in (j - 1, j) if 0 <= k < len(m.elements)]
                if linear:
                    node_trans[node] = [normals[adj[-1], a] for a in range(dim - 1)]
                else:  # a welded node sees the elements of every filament that meets there
                    node_trans[node] = _axial_first(normals, m_adj[node])
                # a welded node carries the rotations of every element that meets there
                node_rot[node] = _rotation_basis(brot, elements.tangent, r_adj[node])
        x0 = np.zeros(n_full)
        fixed_t = np.zeros(n_nodes, bool)
        fixed_r = np.zeros(n_nodes, bool)
        by_id = {m.id: m for m in meshes}
        supported: dict[int, int] = {}
        geo = None
        if box is not None:
            origin = np.asarray(pc.origin_point, float)
            geo = PeriodicGeometry(box, origin, float(pc.gamma), end_image, static_off, None)
        for si, s in enumerate(spec.supports):
            m = by_id[s.filament]
            node = int(m.nodes[_node_index(s.at, m)])
            if geo is not None and geo.on_face(X[node : node + 1], 1e-9)[0]:
                raise ModelError(
                    f"model.supports[{si}] ({s.type}) acts on node {s.at} of {s.filament!r} at "
                    f"{X[node].tolist()}, on a face of the periodic cell, where the filament "
                    "continues into the image cell; a periodic network needs no supports (its "
                    "translation is fixed at one node): remove it or support an interior node"
                )
            if node in supported:
                o = spec.supports[supported[node]]
                same = o.model_dump(exclude={"filament", "at"}) == s.model_dump(
                    exclude={"filament", "at"}
                )
                if same:  # the same support again (e.g. one per filament at a weld): redundant
                    continue
                where = (
                    f"node {_node_index(s.at, m)} of {s.filament!r}"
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
            fixed_t[node] = True
            if s.type == "clamp":
                fixed_r[node] = True
            if s.type == "prescribed":
                d = np.asarray(s.displacement, float)
                if linear:
                    t = elements.tangent[m.elements[min(_node_index(s.at, m), len(m.elements) - 1)]]
                    if abs(d @ t) > 1e-12 * max(1.0, np.linalg.norm(d)):
                        raise ModelError(
                            f"model.supports[{si}]: prescribed displacement {s.displacement} has "
                            "an axial component, but the filament is inextensible (no "
                            "material.EA); give material.EA or a purely transverse displacement"
                        )
                x0[node * nd + np.array(trans)] = d
                if s.rotation is not None:
                    if dim != 2:
                        raise ModelError(
                            f"model.supports[{si}]: a scalar rotation is defined for 2D nodes only"
                        )
                    fixed_r[node] = True
                    x0[node * nd + rots[0]] = s.rotation
        shear = None
        if spec.shear is not None:
            shear = _shear_geometry(spec, X, fixed_t)
            fixed_t[shear.bottom] = True
            fixed_r[shear.bottom] = True
            fixed_t[shear.top] = True
            if spec.shear.plate == "clamp":
                fixed_r[shear.top] = True
            x0[shear.top * nd + trans[0]] = shear.delta
        if geo is not None:
            # the state is the non-affine displacement: x0 carries gamma (y - y0) e_x
            x0[np.arange(n_nodes) * nd + trans[0]] += geo.affine(X)[:, 0]
            pinned = []
            g = sp.coo_matrix(
                (np.ones(n_el), (element_nodes[:, 0], element_nodes[:, 1])),
                shape=(n_nodes, n_nodes),
            )
            import scipy.sparse.csgraph as csg

            _, labels = csg.connected_components(g, directed=False)
            brownian = spec.periodic.rigid_modes == "brownian"
            for lab in [] if brownian else np.unique(labels):
                members = np.flatnonzero(labels == lab)
                if not np.any(fixed_t[members]):
                    fixed_t[members[0]] = True
                    pinned.append(int(members[0]))
            geo = PeriodicGeometry(
                box, geo.origin, geo.gamma, end_image, static_off, np.asarray(pinned, np.int64)
            )
        offset = None
        if geo is not None or np.any(static_off):
            sh = geo.end_shift() if geo is not None else static_off
            offset = np.zeros((n_el, 2, nd))
            offset[:, :, trans] = sh
            offset = offset.reshape(n_el, 2 * nd)
        rows, cols, vals = [], [], []
        n_red = 0
        axial: list[int] = []
        for node in range(n_nodes):
            if not fixed_t[node]:
                for v in node_trans[node]:
                    adj_normals = normals[m_adj[node]].reshape(-1, dim)
                    if not linear and np.all(np.abs(adj_normals @ v) < 1e-12):
                        axial.append(n_red)
                    for a, comp in zip(trans, v, strict=True):
                        if comp != 0.0:
                            rows.append(node * nd + a)
                            cols.append(n_red)
                            vals.append(comp)
                    n_red += 1
            if not fixed_r[node]:
                for v in node_rot[node]:
                    for a, comp in zip(rots, v, strict=True):
                        if comp != 0.0:
                            rows.append(node * nd + a)
                            cols.append(n_red)
                            vals.append(comp)
                    n_red += 1
        P = sp.csr_matrix((vals, (rows, cols)), shape=(n_full, n_red))
        if n_red == 0:
            raise ModelError("model.supports fix every DOF: nothing is left to simulate")

        # Constant matrices.
        bath = spec.bath
        xi = bath.xi if bath else spec.drag
        xi_ax = bath.xi_axial if bath else 0.0
        Ke = elements.bending_stiffness() + elements.axial_stiffness()
        Ce = elements.friction(xi, xi_ax)
        Ce[is_linker] = 0.0  # linkers carry no drag
        K_full = _assemble(Ke, dofmap, n_full)
        C_full = _assemble(Ce, dofmap, n_full)
        f_full = np.zeros(n_full)
        for ld in spec.loads:
            m = by_id[ld.filament]
            if ld.type == "distributed":
                fe = elements.distributed_load(np.asarray(ld.q, float))[m.elements]
                np.add.at(f_full, dofmap[m.elements].ravel(), fe.ravel())
            else:
                node = int(m.nodes[_node_index(ld.at, m)])
                f_full[node * nd + np.array(trans)] += np.asarray(ld.force, float)
                if ld.moment is not None:
                    if dim != 2:
                        raise ModelError(
                            f"model.loads: point load on {ld.filament!r} gives a scalar moment, "
                            "which is defined for 2D models only; drop it in 3D"
                        )
                    f_full[node * nd + rots[0]] += ld.moment

        terms = ["bending"]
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
        if len(linker):
            terms.append(f"spring crosslinks ({len(linker)})")
        if shear is not None:
            terms.append(f"simple shear (gamma = {shear.gamma:g})")
        if geo is not None:
            terms.append(
                f"periodic cell {'x'.join(f'{v:g}' for v in box)} (Lees-Edwards, "
                f"gamma = {geo.gamma:g}"
                + (", Brownian rigid modes)" if spec.periodic.rigid_modes == "brownian" else ")")
            )
        if np.any(x0 != 0.0) and geo is None:
            terms.append("prescribed displacements")
        model = cls(
            spec=spec,
            elements=elements,
            X=X,
            filaments=tuple(meshes),
            element_nodes=element_nodes,
            dofmap=dofmap,
            P=P,
            x0=x0,
            K_full=K_full,
            C_full=C_full,
            f_full=f_full,
            terms=tuple(terms),
            dof_owner=tuple(owner),
            axial_dofs=np.asarray(axial, dtype=np.int64),
            shear=shear,
            periodic=geo,
            element_offset=offset,
            linker_elements=linker,
        )
        if shear is not None:
            model._check_load_path()
        if not model.brownian:
            model.check_constrained()
        return model

    @property
    def brownian(self) -> bool:
        """True when the rigid motions are left free to the drag (``rigid_modes: brownian``):
        the stiffness is singular along them, the drag is not."""
        return self.spec.periodic is not None and self.spec.periodic.rigid_modes == "brownian"

    # -- imposed strain -----------------------------------------------------------------------
    @property
    def strain_version(self) -> int:
        """Counter of :meth:`impose_strain` calls (evaluators compare it to refresh)."""
        return self.__dict__.get("_strain_version", 0)

    @property
    def imposed_strain(self) -> float:
        """The shear strain imposed now: ``periodic.gamma`` or ``shear.gamma``."""
        if self.periodic is not None:
            return self.periodic.gamma
        return self._need_shear().gamma

    def impose_strain(self, gamma: float) -> None:
        """Set the imposed shear strain in place: the Lees--Edwards ``gamma`` of a periodic
        cell (affine part of ``x0`` and image offsets), or the plate displacement
        ``gamma H`` of a ``model.shear`` scene.  The one mutation a model allows, for
        time-dependent protocols (oscillatory shear); force evaluators follow it through
        :attr:`strain_version`.  Cached reduced quantities (``f``, ``K``) do not depend on it
        for extensible models, which are the only ones such protocols run.
        """
        from dataclasses import replace

        g = float(gamma)
        nd = self.node_dofs
        tx = self.elements.translation_dofs[0]
        if self.periodic is not None:
            geo = self.periodic
            dg = g - geo.gamma
            self.x0[np.arange(len(self.X)) * nd + tx] += dg * (self.X[:, 1] - geo.origin[1])
            geo = replace(geo, gamma=g)
            object.__setattr__(self, "periodic", geo)
            self.element_offset.reshape(self.n_elements, 2, nd)[
                :, :, list(self.elements.translation_dofs)
            ] = geo.end_shift()
        else:
            sh = self._need_shear()
            self.x0[sh.top * nd + tx] = g * sh.height
            object.__setattr__(self, "shear", replace(sh, gamma=g, delta=g * sh.height))
        object.__setattr__(self, "_strain_version", self.strain_version + 1)

    # -- derived quantities ---------------------------------------------------------------------
    @property
    def dimension(self) -> int:
        return self.spec.dimension

    @property
    def node_dofs(self) -> int:
        return self.elements.node_dofs

    @property
    def n_full(self) -> int:
        return self.P.shape[0]

    @property
    def n_red(self) -> int:
        return self.P.shape[1]

    @property
    def n_elements(self) -> int:
        return self.elements.n_el

    @property
    def linear(self) -> bool:
        """True on the linear small-deflection path (no EA anywhere)."""
        return not self.elements.nonlinear

    @cached_property
    def frictionless_dofs(self) -> np.ndarray:
        """Reduced DOFs that no drag acts on whatever ``xi_axial`` is (e.g. filament twist)."""
        d = np.abs(self.C).max(axis=1).toarray().ravel()
        return np.flatnonzero(d <= 1e-14 * max(d.max(), 1e-300)).astype(np.int64)

    @property
    def fast_axial(self) -> np.ndarray:
        """Reduced DOFs in equilibrium at every instant: drag-free axial directions when
        ``xi_axial = 0`` plus any DOF no drag acts on (:attr:`frictionless_dofs`)."""
        if self.linear:
            return np.zeros(0, np.int64)
        xi_ax = self.spec.bath.xi_axial if self.spec.bath is not None else 0.0
        axial = self.axial_dofs if xi_ax == 0.0 else np.zeros(0, np.int64)
        return np.union1d(axial, self.frictionless_dofs).astype(np.int64)

    @property
    def bath(self):
        return self.spec.bath

    @property
    def has_loads(self) -> bool:
        return bool(self.spec.loads) or bool(np.any(self.x0))

    @cached_property
    def K(self) -> sp.csc_matrix:
        return (self.P.T @ self.K_full @ self.P).tocsc()

    @cached_property
    def C(self) -> sp.csc_matrix:
        return (self.P.T @ self.C_full @ self.P).tocsc()

    @cached_property
    def f(self) -> np.ndarray:
        """Reduced external load; on the linear path it includes ``-P^T K x0``."""
        f = self.P.T @ self.f_full
        if self.linear and np.any(self.x0):
            f = f - self.P.T @ (self.K_full @ self.x0)
        return np.asarray(f)

    @cached_property
    def element_gather(self) -> sp.csr_matrix:
        """Sparse map from ``q`` to the stacked element DOFs ``x[dofmap]`` (n_el*2nd, n_red)."""
        return self.P[self.dofmap.ravel()].tocsr()

    def full(self, q: np.ndarray) -> np.ndarray:
        """Full displacement ``x = P q + x0`` for ``q`` of shape (..., n_red)."""
        return (self.P @ np.asarray(q).reshape(-1, self.n_red).T).T.reshape(
            q.shape[:-1] + (self.n_full,)
        ) + self.x0

    def element_dofs(self, x: np.ndarray) -> np.ndarray:
        """Element DOF array (..., n_el, 2 nd) gathered from full displacements ``x``, plus the
        constant :attr:`element_offset` (periodic images, spring pre-stretch) where there is one."""
        xe = x[..., self.dofmap]
        return xe if self.element_offset is None else xe + self.element_offset

    def describe_dof(self, i: int, reduced: bool = True) -> str:
        """Human name of a DOF: filament, node index and component."""
        if reduced:
            col = self.P[:, i].tocoo()
            if col.nnz == 0:
                return f"reduced DOF {i}"
            full = int(col.row[np.argmax(np.abs(col.data))])
        else:
            full = i
        node, comp = divmod(full, self.node_dofs)
        fi, j = self.dof_owner[node]
        names = (
            ("ux", "uy", "theta")
            if self.dimension == 2
            else ("ux", "uy", "uz", "theta_x", "theta_y", "theta_z")
        )
        return f"filament {self.filaments[fi].id!r} node {j} ({names[comp]})"

    def filament_reference(self, fi: int) -> np.ndarray:
        """Points ``R`` (k, dim) such that the nodes of filament ``fi`` are drawn at
        ``R + u[nodes]``: ``X[nodes]`` in general; in a periodic cell the filament's own
        unwrapped vertices (plus the constant image offsets), so that a filament crossing the
        cell boundary is drawn as one continuous line."""
        m = self.filaments[fi]
        if self.element_offset is None:
            return self.X[m.nodes]
        t = np.asarray(self.elements.translation_dofs)
        nd = self.node_dofs
        el = m.elements
        R = np.concatenate([self.elements.X1[el], self.elements.X2[el[-1:]]])
        off = np.concatenate(
            [self.element_offset[el][:, t], self.element_offset[el[-1:]][:, nd + t]]
        )
        return R + off

    def element_end_positions(self, x: np.ndarray) -> np.ndarray:
        """Current positions (..., n_el, 2, dim) of the element ends as each element sees them
        (images unwrapped) for full displacements ``x`` (..., n_full)."""
        t = np.asarray(self.elements.translation_dofs)
        nd = self.node_dofs
        xe = self.element_dofs(x)
        X = np.stack([self.elements.X1, self.elements.X2], axis=1)
        return X + np.stack([xe[..., t], xe[..., nd + t]], axis=-2)

    def wrap(self, r: np.ndarray) -> np.ndarray:
        """Fold points ``r`` (..., dim) into the periodic cell, Lees--Edwards images included
        (crossing y shifts x by ``gamma Ly``); the identity without a periodic cell."""
        geo = self.periodic
        if geo is None:
            return np.asarray(r, float)
        r = np.array(r, float, copy=True)
        ny = np.floor((r[..., 1] - geo.origin[1]) / geo.box[1])
        r[..., 1] -= ny * geo.box[1]
        r[..., 0] -= ny * geo.gamma * geo.box[1]
        for a in [0] + list(range(2, self.dimension)):
            r[..., a] -= np.floor((r[..., a] - geo.origin[a]) / geo.box[a]) * geo.box[a]
        return r

    def affine_displacement(self, gamma: float | None = None) -> np.ndarray:
        """Full displacement of the affinely sheared network, ``u = (gamma (y - y_b), 0)``."""
        sh = self._need_shear()
        g = sh.gamma if gamma is None else gamma
        x = np.zeros(self.n_full)
        x[np.arange(len(self.X)) * self.node_dofs] = g * (self.X[:, 1] - sh.y_bottom)
        return x

    @cached_property
    def plate_selector(self) -> np.ndarray:
        """0/1 weights on the stacked element DOFs (n_el * 2 nd) picking the plate x-DOFs."""
        sh = self._need_shear()
        full = np.zeros(self.n_full)
        full[sh.top * self.node_dofs] = 1.0
        return full[self.dofmap.ravel()]

    @cached_property
    def plate_load(self) -> float:
        """External x-load applied directly on the plate nodes (subtracted from the reaction)."""
        sh = self._need_shear()
        return float(self.f_full[sh.top * self.node_dofs].sum())

    @cached_property
    def interior_shear_nodes(self) -> np.ndarray:
        """Nodes strictly between the clamped bottom and the plate (Eq. 19's node set)."""
        sh = self._need_shear()
        edge = np.zeros(len(self.X), bool)
        edge[sh.bottom] = edge[sh.top] = True
        return np.flatnonzero(~edge)

    def initial_q(self) -> np.ndarray:
        """Starting reduced state: the affinely sheared network when the scene shears with
        ``start: affine``, the reference configuration otherwise."""
        if self.shear is None or self.shear.start != "affine" or self.shear.gamma == 0.0:
            return np.zeros(self.n_red)
        # P has orthonormal columns and the affine field matches x0 on the fixed DOFs
        return np.asarray(self.P.T @ (self.affine_displacement() - self.x0))

    def _need_shear(self) -> ShearGeometry:
        if self.shear is None:
            raise ModelError(
                "this quantity needs the simple-shear protocol; add model.shear: {gamma: ...}"
            )
        return self.shear

    def _check_load_path(self) -> None:
        sh = self.shear
        bottom, top = set(sh.bottom.tolist()), set(sh.top.tolist())
        loose = []
        spanning = 0
        for nodes in self.components():
            ns = set(nodes.tolist())
            b, t = bool(ns & bottom), bool(ns & top)
            if b and t:
                spanning += 1
            elif not (b or t):
                loose.append(sorted({self.filaments[self.dof_owner[n][0]].id for n in nodes}))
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

    # -- checks -----------------------------------------------------------------------------------
    def components(self) -> list[np.ndarray]:
        """Node index arrays of the connected parts of the model (shared nodes connect)."""
        import scipy.sparse.csgraph as csg

        n = len(self.X)
        e = self.element_nodes
        g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        k, labels = csg.connected_components(g, directed=False)
        return [np.flatnonzero(labels == i) for i in range(k)]

    def _rigid_basis(
        self, nodes: np.ndarray, X: np.ndarray | None = None, rotations: bool = True
    ) -> tuple[sp.csc_matrix, np.ndarray]:
        """Full-DOF rigid motions of a node set (sparse, n_full x 3 in 2D, x 6 in 3D):
        translations, then (``rotations``) rotations about its centroid, with the nodes at
        ``X`` (default: the model's reference points)."""
        nd, dim = self.node_dofs, self.dimension
        Xf = self.X[nodes] if X is None else X
        c = Xf.mean(axis=0)
        rows, cols, vals = [], [], []
        for a in range(dim):
            rows.append(nodes * nd + a)
            vals.append(np.ones(len(nodes)))
            cols.append(np.full(len(nodes), a))
        rdofs = self.elements.rotation_dofs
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
            shape=(self.n_full, dim + len(axes)),
        )
        return R, c

    def free_rigid_modes(self) -> list[str]:
        """Names of the rigid-body motions that the supports leave free (empty when none).

        A rigid motion ``R c`` of a connected part is free when it lies in the span of the free
        DOFs (``(I - P P^T) R c = 0``; the columns of ``P`` are orthonormal) and costs no energy
        (``K P^T R c = 0``).
        """
        dim = self.dimension
        K = self.K
        kscale = max(abs(K).max(), 1e-300)
        names = []
        for nodes in self.components():
            R, c = self._rigid_basis(nodes)
            R = R.toarray()
            Rr = self.P.T @ R
            outside = R - self.P @ Rr
            A = np.vstack([outside, (K @ Rr) / kscale])
            Cb = _null_space(A, 1e-8)
            if Cb.shape[1] == 0:
                continue
            owner = sorted({self.filaments[self.dof_owner[n][0]].id for n in nodes})
            who = ("filament " if len(owner) == 1 else "filaments ") + ", ".join(
                repr(o) for o in owner
            )
            # canonical basis: pure translations first, then rotations whose translation part
            # is orthogonal to them (so the pivot point is well defined)
            N1 = _null_space(Cb[dim:, :], 1e-8)
            T = Cb @ N1
            N2 = _null_space(N1.T, 1e-8) if N1.shape[1] else np.eye(Cb.shape[1])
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

    def _bodies(self) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """The parts that spring crosslinks join: connected sets of filament elements (welded
        filaments share nodes), each as ``(nodes, X)`` with its nodes at continuous (unwrapped)
        positions, or ``X = None`` where the part closes through its own periodic images (it
        then cannot rotate rigidly at all, or only about its winding axis; only its
        translations are kept, so a mechanism there can be missed, never invented)."""
        import scipy.sparse.csgraph as csg

        n, dim, nd = len(self.X), self.dimension, self.node_dofs
        fil = np.setdiff1d(np.arange(self.n_elements), self.linker_elements)
        e = self.element_nodes[fil]
        # image shift of each element's second node relative to its first
        rel = self.X[e[:, 1]] - self.X[e[:, 0]]
        if self.element_offset is not None:
            off = self.element_offset[fil]
            rel = rel + off[:, nd : nd + dim] - off[:, :dim]
        g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
        k, labels = csg.connected_components(g, directed=False)
        # directed edge list both ways, so a breadth-first tree can place every node
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        vec = np.concatenate([rel, -rel])
        edge_of = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(src, dst, strict=True))}
        gs = sp.coo_matrix((np.ones(len(src)), (src, dst)), shape=(n, n)).tocsr()
        size = max(float(np.ptp(self.X, axis=0).max()), 1e-300)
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

    def floppy_modes(self, tol: float = 1e-12, k_max: int = 24) -> tuple[int, bool, list[str]]:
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
        if len(self.linker_elements) == 0:
            return 0, True, []
        import scipy.sparse.linalg as spla

        from .linalg import sparse_lu

        blocks, owners = [], []
        for nodes, X in self._bodies():
            R, _ = self._rigid_basis(nodes, X, rotations=X is not None)
            norms = np.sqrt(np.asarray(R.multiply(R).sum(axis=0)).ravel())
            blocks.append((R @ sp.diags(1.0 / norms)).tocsc())
            owners.append(nodes)
        if not blocks:
            return 0, True, []
        R = sp.hstack(blocks).tocsc()
        Rr = (self.P.T @ R).tocsc()
        outside = (R - self.P @ Rr).tocsc()
        Ke = self.elements.bending_stiffness() + self.elements.axial_stiffness()
        link = self.linker_elements
        K_link = _assemble(Ke[link], self.dofmap[link], self.n_full)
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
            w = np.array(
                [np.linalg.norm(v[a:b]) for a, b in zip(starts[:-1], starts[1:], strict=True)]
            )
            moving = np.flatnonzero(w > 0.1 * w.max())
            fils = sorted({self.filaments[self.dof_owner[owners[b][0]][0]].id for b in moving})
            more = f" and {len(fils) - 4} more" if len(fils) > 4 else ""
            names.append(", ".join(repr(f) for f in fils[:4]) + more)
        return len(null), exact, names

    def check_constrained(self) -> None:
        """Raise :class:`ModelError` if the supports leave rigid-body modes or mechanisms free."""
        named = self.free_rigid_modes()
        if named:
            raise ModelError(
                f"the model is under-constrained: {len(named)} free rigid-body mode(s) "
                f"({'; '.join(named)}). Add supports (hinge or clamp) that fix them."
            )
        import scipy.sparse.linalg as spla

        try:
            spla.splu(self.K.tocsc())
        except RuntimeError:
            raise ModelError(
                "the stiffness matrix is singular although no rigid-body motion is free: the "
                "model has a zero-energy mechanism; add supports or crosslinks"
            ) from None

    def _path_name(self) -> str:
        if self.linear:
            return "linear small-deflection"
        if self.spec.element_options.get("frame") == "corotational":
            return "nonlinear (co-rotational)"
        return "nonlinear (von Karman)"

    def summary_lines(self) -> list[str]:
        """What the model simulates, as printed by ``femld validate``."""
        return [
            f"element: {self.spec.element} ({self.n_elements} elements, "
            f"{len(self.filaments)} filament(s), dimension {self.dimension})",
            f"DOFs: {self.n_full} full, {self.n_red} free after supports"
            + (" (axial directions eliminated: inextensible linear path)" if self.linear else ""),
            f"path: {self._path_name()}",
            "active physics terms: " + ", ".join(self.terms),
        ] + self._mechanism_lines()

    def _mechanism_lines(self) -> list[str]:
        if len(self.linker_elements) == 0:
            return []
        n, exact, names = self.floppy_modes()
        if n == 0:
            return ["mechanisms: none (the spring crosslinks leave no zero-energy motion)"]
        return [
            f"mechanisms: {'' if exact else 'at least '}{n} zero-energy (floppy) mode(s) left "
            "by the spring crosslinks, e.g. moving filaments "
            + "; ".join(f"[{f}]" for f in names)
            + " (their linear stiffness is zero: k_bend > 0 or more crosslinks remove them)"
        ]


def _null_space(A: np.ndarray, rcond: float) -> np.ndarray:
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
    return [t[0], *_null_space(t[:1], 1e-12).T]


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
        idx = [int(by_id[f].nodes[_node_index(at, by_id[f])]) for f, at in c.nodes]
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


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.where(np.abs(v) < 1e-12, 0.0, v)) + ")"


def _node_index(at, mesh: FilamentMesh) -> int:
    if at == "start":
        return 0
    if at == "end":
        return len(mesh.nodes) - 1
    return int(at)


def _assemble(Ke: np.ndarray, dofmap: np.ndarray, n: int) -> sp.csr_matrix:
    """Sum element matrices (n_el, k, k) into a sparse (n, n) matrix with precomputed indices."""
    k = dofmap.shape[1]
    rows = np.repeat(dofmap, k, axis=1).ravel()
    cols = np.tile(dofmap, (1, k)).ravel()
    return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))


register_compiler(Model.from_spec)
