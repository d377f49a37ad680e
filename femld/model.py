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

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from . import mechanisms
from .compile import FilamentMesh, ShearGeometry, compile_fields, mesh_nodes
from .errors import ModelError
from .periodic import PeriodicGeometry
from .scene import ModelSpec, Scene, register_compiler

__all__ = [
    "Model",
    "ModelError",
    "FilamentMesh",
    "ShearGeometry",
    "mesh_nodes",
    "as_model",
    "as_spec",
]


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
        """Compile ``spec`` (the stages of :mod:`femld.compile`), then check that a shear scene
        has a load path and that the supports leave no rigid motion free."""
        model = cls(**compile_fields(spec))
        if model.shear is not None:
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
    #: cached quantities that do not depend on the imposed strain, shared by :meth:`at_strain`
    #: (``f`` too on the nonlinear path, where it holds the external load alone)
    _STRAIN_FREE = (
        "K",
        "C",
        "element_gather",
        "frictionless_dofs",
        "plate_selector",
        "plate_load",
        "interior_shear_nodes",
    )

    @property
    def imposed_strain(self) -> float:
        """The shear strain imposed now: ``periodic.gamma`` or ``shear.gamma``."""
        if self.periodic is not None:
            return self.periodic.gamma
        return self._need_shear().gamma

    def at_strain(self, gamma: float) -> Model:
        """The same model under the imposed shear strain ``gamma``: the Lees--Edwards
        ``gamma`` of a periodic cell (affine part of ``x0`` and image offsets), or the plate
        displacement ``gamma H`` of a ``model.shear`` scene.

        A new frozen model; ``self`` is not changed.  Only ``x0``, :attr:`element_offset` and
        the geometry are new (``O(n_full + n_el)`` copies); every other array and the
        strain-free cached matrices are shared, so a protocol (:mod:`femld.protocols`) can
        take one per step.  The strain a run is at lives in its
        :attr:`~femld.integrators.base.State.params`, not in the model.
        """
        g = float(gamma)
        if g == self.imposed_strain:
            return self
        nd = self.node_dofs
        tx = self.elements.translation_dofs[0]
        x0 = self.x0.copy()
        update: dict = {"x0": x0}
        if self.periodic is not None:
            geo = self.periodic
            x0[np.arange(len(self.X)) * nd + tx] += (g - geo.gamma) * (self.X[:, 1] - geo.origin[1])
            geo = replace(geo, gamma=g)
            off = self.element_offset.copy()
            off.reshape(self.n_elements, 2, nd)[:, :, list(self.elements.translation_dofs)] = (
                geo.end_shift()
            )
            update.update(periodic=geo, element_offset=off)
        else:
            sh = self._need_shear()
            x0[sh.top * nd + tx] = g * sh.height
            update["shear"] = replace(sh, gamma=g, delta=g * sh.height)
        new = replace(self, **update)
        keep = self._STRAIN_FREE + (() if self.linear else ("f",))
        new.__dict__.update({k: self.__dict__[k] for k in keep if k in self.__dict__})
        return new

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
        mechanisms.check_load_path(self)

    # -- checks (femld.mechanisms) ----------------------------------------------------------------
    def components(self) -> list[np.ndarray]:
        """Node index arrays of the connected parts of the model (shared nodes connect)."""
        return mechanisms.components(self)

    def free_rigid_modes(self) -> list[str]:
        """Names of the rigid-body motions the supports leave free (:mod:`femld.mechanisms`)."""
        return mechanisms.free_rigid_modes(self)

    def floppy_modes(self, tol: float = 1e-12, k_max: int = 24) -> tuple[int, bool, list[str]]:
        """Zero-energy mechanisms the spring crosslinks leave: ``(count, exact, names)``, see
        :func:`femld.mechanisms.floppy_modes`."""
        return mechanisms.floppy_modes(self, tol, k_max)

    def check_constrained(self) -> None:
        """Raise :class:`ModelError` if the supports leave a rigid-body mode or a DOF without
        stiffness (:func:`femld.mechanisms.check_constrained`)."""
        mechanisms.check_constrained(self)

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
        return mechanisms.mechanism_lines(self)


register_compiler(Model.from_spec)


def as_spec(network) -> ModelSpec:
    """The :class:`~femld.scene.ModelSpec` of ``network``: a spec itself, a compiled
    :class:`Model`'s or a :class:`~femld.scene.Scene`'s (the one conversion every function
    taking "a network" uses)."""
    if isinstance(network, Model):
        return network.spec
    if isinstance(network, Scene):
        return network.model
    if isinstance(network, ModelSpec):
        return network
    raise TypeError(
        f"expected a ModelSpec, Scene or Model, got {type(network).__name__}; build one with "
        "femld.Scene.from_yaml(...) or a generator of femld.networks"
    )


def as_model(network) -> Model:
    """``network`` compiled: a :class:`Model` itself, else :meth:`Model.from_spec` of
    :func:`as_spec`."""
    return network if isinstance(network, Model) else Model.from_spec(as_spec(network))
