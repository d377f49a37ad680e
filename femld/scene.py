"""Declarative scenes: the YAML/JSON contract of femld (pydantic v2, frozen).

A :class:`Scene` holds a ``model`` (filaments, supports, loads, thermal bath), an ``integrator``
spec, a ``run`` spec and the list of observables to ``observe``.  Every model is immutable;
changing a scene means building a new one (``scene.model_copy(update=...)``) and compiling again.

Units are whatever consistent set the user picks; the examples use reduced units with
``kT = 1``, ``xi = 1`` and ``L = 1`` so that ``EI`` is ``EI / (kT L)`` and time is in units of
``xi L^4 / (kT L)``.  Physical presets live in :mod:`femld.materials`.

Validation happens here: a bad scene fails at construction with a message naming the field and
the fix.  Every number must be finite (``.inf`` and ``.nan`` are refused) and the material, bath
and drag values must lie in the ranges where float64 arithmetic still resolves the model
(:data:`MAGNITUDE_RANGE` for each value, :data:`EI_KT_L_RANGE` and :data:`EA_L2_EI_RANGE` for the
dimensionless groups; see :func:`check_numeric_ranges`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PositiveInt,
    field_validator,
    model_serializer,
    model_validator,
)

from . import registry
from .errors import SceneError

__all__ = [
    "MAGNITUDE_RANGE",
    "EI_KT_L_RANGE",
    "EA_L2_EI_RANGE",
    "GJ_EI_RANGE",
    "Material",
    "Filament",
    "Hinge",
    "Clamp",
    "Prescribed",
    "Support",
    "DistributedLoad",
    "PointLoad",
    "Load",
    "RigidCrosslink",
    "SpringCrosslink",
    "Crosslink",
    "SimpleShear",
    "PeriodicCell",
    "ThermalBath",
    "ModelSpec",
    "IntegratorSpec",
    "RunSpec",
    "ObservableSpec",
    "RecordSpec",
    "SolverSpec",
    "Scene",
    "SceneError",
]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


NodeRef = Literal["start", "end"] | Annotated[int, Field(ge=0)]

#: a finite float (``.inf`` and ``.nan`` are refused with "Input should be a finite number")
Finite = Annotated[float, Field(allow_inf_nan=False)]
PositiveFinite = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFinite = Annotated[float, Field(ge=0, allow_inf_nan=False)]

#: range of every material, bath and drag value and of every coordinate, load and displacement
#: component (absolute values; zero is allowed where the field allows it): products of three
#: such numbers stay inside float64's range (1e-308 .. 1e308), as the stiffness, friction and
#: noise matrices need
MAGNITUDE_RANGE = (1e-100, 1e100)
#: range of ``EI / (kT L)`` (persistence length over filament length): below it the thermal
#: deflections ``~ sqrt(kT L^3 / EI)`` exceed the filament length by orders of magnitude and every
#: run leaves its physical bounds; above it they fall below ``1e-5 L``, so the von Karman strain
#: ``(w')^2 / 2 ~ 1e-10`` keeps fewer than 6 of float64's 16 digits next to the O(1) coordinates
EI_KT_L_RANGE = (1e-6, 1e10)
#: range of ``EA L^2 / EI`` (stretching over bending stiffness; ``4 (L / a)^2`` for a solid rod of
#: radius ``a``): above it the stiffness matrix's condition number passes ``1e12 n`` and the
#: solves keep fewer than 4 digits; below it the filament is softer in stretching than in
#: bending, which no slender rod is (the von Karman kinematics no longer hold)
EA_L2_EI_RANGE = (1e-2, 1e12)
#: range of ``GJ / EI`` (torsional over bending rigidity; 1 / (1 + poisson) for a solid rod)
GJ_EI_RANGE = (1e-6, 1e6)


class Material(_Frozen):
    """Elastic constants of a filament.

    Attributes
    ----------
    EI : float
        Bending rigidity [energy x length]; ``EI = kT * L_p`` with ``L_p`` the persistence length.
        Finite, within :data:`MAGNITUDE_RANGE`; with a bath ``EI / (kT L)`` must lie in
        :data:`EI_KT_L_RANGE` (1e-6 .. 1e10) for every filament of length ``L``.
    EA : float, optional
        Stretching rigidity [force].  Absent: the filament is inextensible and small-deflection
        (the linear path of Eqs. 2-11).  Present: extensible with the von Karman strain (Eq. 12);
        ``EA L^2 / EI`` must lie in :data:`EA_L2_EI_RANGE` (1e-2 .. 1e12).
    """

    EI: PositiveFinite = Field(
        description="bending rigidity kT L_p [energy x length]; with a bath EI / (kT L) must "
        "lie in 1e-6 .. 1e10 (float64 resolves the thermal deflections there)",
    )
    EA: PositiveFinite | None = Field(
        None,
        description="stretching rigidity [force]; EA L^2 / EI must lie in 1e-2 .. 1e12 (above "
        "it the stiffness matrix is too ill-conditioned for float64)",
    )
    GJ: PositiveFinite | None = Field(
        None,
        description="torsional rigidity kT L_T [energy x length]; used by twist-bend elements; "
        "GJ / EI must lie in 1e-6 .. 1e6",
    )
    twist_bend: Finite | None = Field(
        None,
        description="twist-bend coupling rigidity kT L_TB (Eq. 20) [energy x length]; needs GJ "
        "and twist_bend^2 < EI GJ",
    )

    @model_validator(mode="after")
    def _coupling_needs_torsion(self) -> Material:
        if self.twist_bend is not None:
            if self.GJ is None:
                raise ValueError(
                    "material.twist_bend couples twist to bending and needs material.GJ "
                    "(torsional rigidity kT L_T); give GJ or drop twist_bend"
                )
            if self.twist_bend**2 >= self.EI * self.GJ:
                raise ValueError(
                    f"material.twist_bend = {self.twist_bend} makes the twist-bend energy "
                    f"indefinite: need twist_bend^2 < EI * GJ = {self.EI * self.GJ:.6g}"
                )
        return self


class Filament(_Frozen):
    """One filament: an undeformed centreline polyline meshed with beams.

    Give either ``n_elements`` (distributed over the polyline's segments in proportion to their
    lengths, at least one each) or ``element_size`` ``h`` (each segment gets
    ``ceil(length / h)`` equal elements, at least one).  Every polyline vertex is a node;
    :meth:`vertex_nodes` gives their node indices, which crosslinks and supports use.
    """

    id: str = Field(min_length=1)
    points: list[list[Finite]]
    n_elements: PositiveInt | None = None
    element_size: PositiveFinite | None = None
    material: Material

    @field_validator("points")
    @classmethod
    def _check_points(cls, pts: list[list[float]]) -> list[list[float]]:
        if len(pts) < 2:
            raise ValueError(
                "a filament needs at least two points (start and end of its centreline); "
                "give e.g. points: [[0, 0], [1, 0]]"
            )
        dim = len(pts[0])
        if dim not in (2, 3) or any(len(p) != dim for p in pts):
            raise ValueError("every point needs the same number of coordinates, 2 or 3")
        if not all(math.isfinite(c) for p in pts for c in p):
            raise ValueError("point coordinates must be finite numbers")
        big = max(abs(c) for p in pts for c in p)
        if big > MAGNITUDE_RANGE[1]:
            raise ValueError(
                f"a point coordinate is {big:.3g}, beyond {MAGNITUDE_RANGE[1]:g}; rescale the "
                "length unit (e.g. filament length L = 1)"
            )
        for i in range(len(pts) - 1):
            seg = math.dist(pts[i], pts[i + 1])
            if seg <= 1e-12 * max(1.0, max(abs(c) for c in pts[i])):
                raise ValueError(
                    f"segment {i} (points {i} and {i + 1}) has zero length; "
                    "remove the repeated point"
                )
        return pts

    @model_validator(mode="after")
    def _enough_elements(self) -> Filament:
        if (self.n_elements is None) == (self.element_size is None):
            raise ValueError(
                f"filament {self.id!r}: give exactly one of n_elements (a total count) or "
                "element_size (largest element length h)"
            )
        if self.n_elements is not None and self.n_elements < len(self.points) - 1:
            raise ValueError(
                f"n_elements = {self.n_elements} is fewer than the {len(self.points) - 1} "
                "polyline segments; give at least one element per segment"
            )
        return self

    @property
    def dimension(self) -> int:
        return len(self.points[0])

    def segment_lengths(self) -> list[float]:
        return [math.dist(a, b) for a, b in zip(self.points[:-1], self.points[1:], strict=True)]

    def segment_counts(self) -> list[int]:
        """Number of elements on each polyline segment."""
        seg = self.segment_lengths()
        if self.element_size is not None:
            # the relative slack keeps a segment of exactly k h at k elements
            return [max(1, math.ceil(s / self.element_size * (1.0 - 1e-12))) for s in seg]
        return allocate_elements(self.n_elements, seg)

    @property
    def total_elements(self) -> int:
        return sum(self.segment_counts())

    def vertex_nodes(self) -> list[int]:
        """Node index of every polyline vertex (0 for the first, ``total_elements`` last)."""
        out = [0]
        for c in self.segment_counts():
            out.append(out[-1] + c)
        return out


def allocate_elements(n: int, seg: list[float]) -> list[int]:
    """Split ``n`` elements over segments in proportion to length, at least one each."""
    k = len(seg)
    total = sum(seg)
    rest = n - k
    share = [s / total * rest for s in seg]
    add = [math.floor(x) for x in share]
    left = rest - sum(add)
    order = sorted(range(k), key=lambda i: -(share[i] - add[i]))
    for i in order[:left]:
        add[i] += 1
    return [1 + a for a in add]


class _NodeSupport(_Frozen):
    filament: str
    at: NodeRef


class Hinge(_NodeSupport):
    """Displacement of the node fixed to zero; rotation free."""

    type: Literal["hinge"]


class Clamp(_NodeSupport):
    """Displacement and rotation of the node fixed to zero."""

    type: Literal["clamp"]


class Prescribed(_NodeSupport):
    """Node displacement fixed to ``displacement`` (global frame); rotation free unless given."""

    type: Literal["prescribed"]
    displacement: list[Finite]
    rotation: Finite | None = None


Support = Annotated[Hinge | Clamp | Prescribed, Field(discriminator="type")]


class DistributedLoad(_Frozen):
    """Constant force per unit length ``q`` (global frame) on every element of a filament."""

    type: Literal["distributed"]
    filament: str
    q: list[Finite]


class PointLoad(_Frozen):
    """Force (global frame) and optional moment on one node."""

    type: Literal["point"]
    filament: str
    at: NodeRef
    force: list[Finite]
    moment: Finite | None = None


Load = Annotated[DistributedLoad | PointLoad, Field(discriminator="type")]


class RigidCrosslink(_Frozen):
    """Welds filament nodes into one node: all displacements and rotations shared.

    ``nodes: [[f1, 3], [f2, 5]]`` (filament id, node index or start/end); the nodes must sit at
    the same reference position.
    """

    type: Literal["rigid"]
    nodes: list[tuple[str, NodeRef]] = Field(min_length=2)


class SpringCrosslink(_Frozen):
    """A compliant linker: a central spring between two filament nodes.

    ``{type: spring, nodes: [[f1, 3], [f2, 5]], k: 100.0, rest_length: 0.02}``.  Energy
    ``k (l - l0)^2 / 2`` with ``l`` the current node distance [k: force / length]; ``l0``
    defaults to the reference distance (the linker is unstressed as built), which must then be
    positive.  ``k_bend`` (default 0) adds a bending stiffness ``EI = k_bend`` to the linker, so
    that it also resists relative rotation of the two nodes; 0 is a freely hinged spring.  The
    linker has no drag and no noise of its own (its end nodes have theirs).
    """

    type: Literal["spring"]
    nodes: list[tuple[str, NodeRef]] = Field(min_length=2, max_length=2)
    k: PositiveFinite
    rest_length: PositiveFinite | None = None
    k_bend: NonNegativeFinite = 0.0


Crosslink = Annotated[RigidCrosslink | SpringCrosslink, Field(discriminator="type")]


class PeriodicCell(_Frozen):
    """A periodic cell with Lees--Edwards shear: ``periodic: {box: [Lx, Ly], gamma: 0.0}``.

    The cell is ``origin + [0, Lx) x [0, Ly) (x [0, Lz))``.  Filaments may extend past it: a
    filament that leaves the cell continues from the image side (its polyline is given
    unwrapped).  The image across y is offset by ``gamma * Ly`` along x (Lees--Edwards), the
    images across x (and z) are not offset.  A rigid crosslink may join nodes that coincide
    modulo the cell; a spring crosslink joins the nearest images of its two nodes.  The state
    holds the displacement relative to the affine field ``gamma (y - y0) e_x`` (the solvent is
    sheared affinely, so the drag acts on the non-affine motion only).  The rigid translation
    of each connected cluster is fixed at its first node (energy, forces and stress are
    translation invariant, so no measured quantity changes): ``rigid_modes: pinned``, the
    default.  ``rigid_modes: brownian`` fixes nothing: the rigid translations (and the
    rotations of clusters that do not wrap around the cell, such as free filaments in a
    suspension) diffuse under the drag, as they do in a solvent.  A pinned node holds its
    filament still relative to the affine flow, a local defect in the dynamics of a free or
    self-closing filament; ``brownian`` leaves none.  It needs drag on every DOF
    (``bath.xi_axial > 0``); static solves regularise the free modes.
    """

    box: list[PositiveFinite] = Field(min_length=2, max_length=3)
    gamma: Finite = 0.0
    origin: list[Finite] | None = None
    rigid_modes: Literal["pinned", "brownian"] = "pinned"

    @property
    def lengths(self) -> list[float]:
        return [float(v) for v in self.box]

    @property
    def origin_point(self) -> list[float]:
        return [0.0] * len(self.box) if self.origin is None else [float(v) for v in self.origin]


class SimpleShear(_Frozen):
    """Simple-shear protocol: ``shear: {gamma: 0.001}``.

    Nodes on the bottom edge (``y = bottom``) are clamped; nodes on the top edge (``y = top``)
    are attached to a rigid plate displaced by ``Delta = gamma * H`` along x (``H = top -
    bottom``); the lateral sides are free.  ``plate: clamp`` also locks the rotation of the
    plate nodes (the plate is rigid), ``hinge`` leaves it free.  Edges default to the lowest and
    highest node; a node is on an edge when it lies within ``tolerance * H`` of it.  Runs start
    from the affinely sheared network (``start: affine``, the paper's choice) or from the
    reference configuration (``start: reference``).
    """

    gamma: Finite = 0.0
    bottom: Finite | None = None
    top: Finite | None = None
    plate: Literal["clamp", "hinge"] = "clamp"
    tolerance: PositiveFinite = 1e-6
    start: Literal["affine", "reference"] = "affine"

    @model_validator(mode="after")
    def _edges_ordered(self) -> SimpleShear:
        if self.bottom is not None and self.top is not None and self.top <= self.bottom:
            raise ValueError(f"shear.top = {self.top} must lie above shear.bottom = {self.bottom}")
        if not math.isfinite(self.gamma):
            raise ValueError("shear.gamma must be a finite number")
        return self


class ThermalBath(_Frozen):
    """Thermal reservoir: temperature and drag.

    Attributes
    ----------
    kT : float
        Thermal energy k_B T [energy].
    xi : float
        Transverse drag per unit length [force x time / length^2] (``~4 pi mu``).
    xi_axial : float
        Axial drag per unit length; 0 means axial motion is fast (the paper's scheme).
    noise : {"element", "consistent"}
        ``element``: the paper's element-uniform random load, variance ``2 xi kT / (dx dt)``
        (Eq. 8).  ``consistent``: Gaussian nodal loads of covariance ``2 kT C / dt`` with C the
        assembled friction matrix, which satisfies fluctuation-dissipation exactly for the
        discrete model.

    All values finite, ``kT``, ``xi`` and a nonzero ``xi_axial`` within :data:`MAGNITUDE_RANGE`.
    """

    kT: PositiveFinite = Field(description="thermal energy k_B T [energy], 1e-100 .. 1e100")
    xi: PositiveFinite = Field(
        description="transverse drag per unit length [force x time / length^2], 1e-100 .. 1e100"
    )
    xi_axial: NonNegativeFinite = Field(
        0.0, description="axial drag per unit length; 0: fast axial motion; else 1e-100 .. 1e100"
    )
    noise: Literal["element", "consistent"] = "element"


class ModelSpec(_Frozen):
    """The physical system: filaments, supports, loads and (optionally) a thermal bath.

    Without ``bath`` the model is at zero temperature: no noise term at all, and the drag
    defaults to ``drag`` (used for relaxation dynamics).
    """

    dimension: Literal[2, 3] = 2
    element: str = "beam2d"
    bath: ThermalBath | None = None
    drag: PositiveFinite = Field(
        1.0, description="transverse drag per unit length when no bath is given, 1e-100 .. 1e100"
    )
    filaments: list[Filament] = Field(min_length=1)
    supports: list[Support] = Field(default_factory=list)
    loads: list[Load] = Field(default_factory=list)
    crosslinks: list[Crosslink] = Field(default_factory=list)
    shear: SimpleShear | None = None
    periodic: PeriodicCell | None = None
    element_options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("element")
    @classmethod
    def _known_element(cls, name: str) -> str:
        registry.elements.get(name)  # raises with the list of known names
        return name

    @model_validator(mode="after")
    def _cross_check(self) -> ModelSpec:
        ids = [f.id for f in self.filaments]
        dup = {i for i in ids if ids.count(i) > 1}
        if dup:
            raise ValueError(f"filament ids must be unique; repeated: {sorted(dup)}")
        for f in self.filaments:
            if f.dimension != self.dimension:
                raise ValueError(
                    f"filament {f.id!r} has {f.dimension}D points but the model is "
                    f"dimension: {self.dimension}; give {self.dimension} coordinates per point "
                    "or change dimension"
                )
        if self.periodic is not None:
            pc = self.periodic
            if self.shear is not None:
                raise ValueError(
                    "model.periodic and model.shear exclude each other: a periodic cell is "
                    "sheared through periodic.gamma (Lees-Edwards), the box protocol through "
                    "shear.gamma; keep one"
                )
            if len(pc.box) != self.dimension:
                raise ValueError(
                    f"periodic.box has {len(pc.box)} lengths but the model is dimension: "
                    f"{self.dimension}; give one cell length per axis"
                )
            if pc.origin is not None and len(pc.origin) != self.dimension:
                raise ValueError(
                    f"periodic.origin has {len(pc.origin)} components; give {self.dimension}"
                )
        by_id = {f.id: f for f in self.filaments}
        nodes = {f.id: f.total_elements + 1 for f in self.filaments}
        for ci, c in enumerate(self.crosslinks):
            for fid, at in c.nodes:
                if fid not in by_id:
                    raise ValueError(
                        f"crosslinks[{ci}] names unknown filament {fid!r}; known filaments: {ids}"
                    )
                if isinstance(at, int) and at >= nodes[fid]:
                    raise ValueError(
                        f"crosslinks[{ci}]: filament {fid!r} has nodes 0..{nodes[fid] - 1}, not "
                        f"{at}; use start, end or an index in range"
                    )
        items = [("supports", s) for s in self.supports] + [("loads", s) for s in self.loads]
        for where, item in items:
            if item.filament not in by_id:
                raise ValueError(
                    f"{where}: {item.type} names unknown filament {item.filament!r}; "
                    f"known filaments: {ids}"
                )
            at = getattr(item, "at", None)
            if isinstance(at, int) and at >= nodes[item.filament]:
                raise ValueError(
                    f"{where}: {item.type} on filament {item.filament!r} at node {at}, but it "
                    f"has nodes 0..{nodes[item.filament] - 1}; use start, end or an index in range"
                )
            for key in ("displacement", "q", "force"):
                vec = getattr(item, key, None)
                if vec is not None and len(vec) != self.dimension:
                    raise ValueError(
                        f"{where}: {item.type}.{key} has {len(vec)} components; a "
                        f"{self.dimension}D model needs {self.dimension}"
                    )
        check_numeric_ranges(self)
        return self


class IntegratorSpec(BaseModel):
    """Integrator name, time step and scheme-specific options (``theta`` and so on).

    Options other than ``type`` and ``dt`` are passed to the integrator class, which validates
    them when the simulation is built.
    """

    model_config = ConfigDict(frozen=True, extra="allow")

    type: str = "euler-maruyama"
    dt: PositiveFinite

    @field_validator("type")
    @classmethod
    def _known_integrator(cls, name: str) -> str:
        registry.integrators.get(name)
        return name

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class RunSpec(_Frozen):
    """How long to run, what to sample and how many independent ensemble members.

    Attributes
    ----------
    t_end : float
        Simulated time at the end of the run.
    burn_in : float
        Samples before this time are not used for averages.
    sample_every : int
        Observables are evaluated every this many steps.
    ensemble : int
        Number of independent trajectories run side by side (the leading state axis).
    seed : int
        Seed of the random stream (``numpy.random.SeedSequence``).
    start : {"equilibrium", "reference"}, optional
        Starting state.  ``equilibrium`` (the default of runs with a bath) draws each member
        from the model's equilibrium: exactly ``N(K^-1 f, kT K^-1)`` on linear models, the
        Laplace approximation at the athermal equilibrium on extensible ones
        (:mod:`femld.start`).  ``reference`` starts from the reference configuration, or from
        the affinely sheared network of a ``model.shear`` scene with ``start: affine`` (the
        default without a bath).
    """

    t_end: PositiveFinite
    burn_in: NonNegativeFinite = 0.0
    sample_every: PositiveInt = 1
    ensemble: PositiveInt = 1
    seed: Annotated[int, Field(ge=0)] = 0
    start: Literal["equilibrium", "reference"] | None = None

    @model_validator(mode="after")
    def _burn_in_before_end(self) -> RunSpec:
        if self.burn_in >= self.t_end:
            raise ValueError(
                f"burn_in = {self.burn_in} must be smaller than t_end = {self.t_end}, "
                "otherwise nothing is averaged"
            )
        return self


class ObservableSpec(_Frozen):
    """An observable by registry name, optionally restricted to one filament.

    Attributes
    ----------
    name : str
        Registry name (``shear_force``, ``energy``, ...).
    filament : str, optional
        Restrict the observable to this filament.  Required in a scene with several filaments
        for the observables that measure one filament (``midpoint_w2``,
        ``midpoint_deflection``, ``end_to_end``; the error lists the ids); ``energy`` and
        ``axial_force`` without it cover the whole model.  Note that on the linear
        (inextensible, small-deflection) path ``end_to_end`` can exceed the filament length:
        the ends keep their axial positions while the filament bends (a cantilever's tip
        deflects without moving back), see :mod:`femld.observables`.
    estimator : {"plain", "zero-variance"}
        ``plain``: the observable itself.  ``zero-variance``: the observable plus a Stein
        control variate of zero mean under the Boltzmann distribution (same mean, far smaller
        variance; needs a bath and exact stationary sampling, see
        :class:`femld.estimators.ZeroVariance`).  A scene may observe both versions.
    """

    name: str
    filament: str | None = None
    estimator: Literal["plain", "zero-variance"] = "plain"

    @field_validator("name")
    @classmethod
    def _known(cls, name: str) -> str:
        registry.observables.get(name)
        return name

    @model_serializer(mode="wrap")
    def _omit_plain(self, handler):
        # the default estimator is left out, so scenes without one serialise as before
        d = handler(self)
        if isinstance(d, dict) and d.get("estimator") == "plain":
            del d["estimator"]
        return d

    @property
    def key(self) -> str:
        """Key in ``summary.json``: ``name`` or ``name[filament]``, with the suffix ``:zv`` for
        the zero-variance estimator (``shear_force:zv``, ``energy[f1]:zv``)."""
        base = self.name if self.filament is None else f"{self.name}[{self.filament}]"
        return base if self.estimator == "plain" else f"{base}:zv"


class RecordSpec(_Frozen):
    """Trajectory recording: ``record: {rerun: run.rrd, every: 100}``.

    ``every`` defaults to ``run.sample_every`` so that ``femld replay`` reproduces the run's
    summary exactly.
    """

    rerun: str | None = None
    every: PositiveInt | None = None


class SolverSpec(_Frozen):
    """The sparse linear-solver backend of the factorisations a step makes:
    ``solver: {backend: auto}``.

    ``auto`` (default): Intel MKL PARDISO where the extra ``femld[mkl]`` is installed and the
    system has at least :data:`femld.linalg.PARDISO_MIN` unknowns, else qdldl (an LDL^T with
    the ordering kept between refactorisations) from :data:`femld.linalg.SMALL` unknowns,
    else SuperLU; ``sparse-lu``: SuperLU always; ``qdldl``, ``pardiso``: that backend
    (refused where it is not installed).  PARDISO and qdldl analyse the run's one sparsity
    pattern once and refactorise numerically after (PARDISO 31 ms against SuperLU's 104 ms
    on a 23 382-DOF network; qdldl: ``benchmarks/bench_solver.py``); results agree to the
    factorisations' rounding, not bitwise, between backends.
    """

    backend: Literal["auto", "sparse-lu", "qdldl", "pardiso"] = "auto"


class Scene(_Frozen):
    """A complete simulation request: model, integrator, run, observables, recording and the
    linear-solver backend."""

    model: ModelSpec
    integrator: IntegratorSpec | None = None
    run: RunSpec | None = None
    observe: list[ObservableSpec] = Field(default_factory=lambda: [])
    record: RecordSpec | None = None
    solver: SolverSpec | None = None

    @field_validator("observe", mode="before")
    @classmethod
    def _names_to_specs(cls, v: Any) -> Any:
        if isinstance(v, list):
            return [{"name": o} if isinstance(o, str) else o for o in v]
        return v

    @model_validator(mode="after")
    def _observed_filaments_exist(self) -> Scene:
        ids = {f.id for f in self.model.filaments}
        for o in self.observe:
            if o.filament is not None and o.filament not in ids:
                raise ValueError(
                    f"observe: {o.name} names unknown filament {o.filament!r}; "
                    f"known filaments: {sorted(ids)}"
                )
        return self

    # -- I/O -----------------------------------------------------------------------------------
    @classmethod
    def from_yaml(cls, source: str | Path) -> Scene:
        """Read a scene from a YAML (or JSON) file path or from YAML text."""
        text = _read_text(source)
        name = str(source) if isinstance(source, Path) or text is not source else "scene text"
        data = load_yaml(text, name)
        if not isinstance(data, dict):
            what = "is empty" if data is None else f"holds the single value {str(data)[:40]!r}"
            raise SceneError(
                f"{name} {what}, not a mapping; a scene file is a mapping with at least a "
                "'model' key (model:, integrator:, run:, observe:)"
            )
        if "model" not in data and ("vary" in data or "scene" in data):
            raise SceneError(
                f"{name} is a sweep file (its keys are {', '.join(sorted(map(str, data)))}), not "
                f"a scene; run it with `femld sweep {name} --out DIR`, or give the scene file it "
                "names"
            )
        return cls.model_validate(data)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (what YAML/JSON hold); observables without a filament as strings."""
        d = self.model_dump(mode="json", exclude_none=True)
        d["observe"] = [o["name"] if set(o) == {"name"} else o for o in d["observe"]]
        return d

    def to_yaml(self) -> str:
        """YAML text that :meth:`from_yaml` reads back to an equal scene."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    def compile(self):
        """Build the immutable :class:`femld.model.Model` of this scene's ``model``.

        The scene layer sits below the model layer and does not import it: ``femld.model``
        registers its compiler here when it is imported (:func:`register_compiler`), which
        importing any part of femld does."""
        if _COMPILER is None:  # pragma: no cover - femld/__init__ always imports femld.model
            raise RuntimeError("no model compiler registered; import femld.model first")
        return _COMPILER(self.model)


#: ``ModelSpec -> Model``, registered by :mod:`femld.model` (see :meth:`Scene.compile`)
_COMPILER = None


def register_compiler(fn) -> None:
    """Install ``fn(model_spec) -> Model`` as the compiler :meth:`Scene.compile` calls."""
    global _COMPILER
    _COMPILER = fn


def load_yaml(text: str, name: str = "scene text") -> Any:
    """``yaml.safe_load`` with syntax errors turned into a :class:`SceneError` naming the line,
    the column and the usual fix."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        ctx = getattr(e, "context", None) or ""
        opened = getattr(e, "context_mark", None)
        if "'\\t'" in problem:
            fix = "YAML indents with spaces only: replace the tab character(s) with spaces"
        elif "flow" in ctx and opened is not None:
            bracket = "{" if "mapping" in ctx else "["
            fix = (
                f"the '{bracket}' opened at line {opened.line + 1}, column {opened.column + 1} "
                f"is not closed where expected: close it, and separate its entries with ','"
            )
        elif "quoted" in ctx:
            fix = "close the quoted string"
        else:
            fix = "check the indentation and the ':' after each key near that line"
        detail = f"{problem} ({ctx})" if ctx else problem
        raise SceneError(f"{name}: YAML syntax error{where}: {detail}; {fix}") from None


def _fmt_range(r: tuple[float, float]) -> str:
    return f"{r[0]:g} .. {r[1]:g}"


def check_numeric_ranges(spec: ModelSpec) -> None:
    """Raise ``ValueError`` naming the field when a material, bath or drag value, or one of the
    dimensionless groups ``EI / (kT L)``, ``EA L^2 / EI`` and ``GJ / EI``, lies outside the
    range where float64 still resolves the model (:data:`MAGNITUDE_RANGE`,
    :data:`EI_KT_L_RANGE`, :data:`EA_L2_EI_RANGE`, :data:`GJ_EI_RANGE`)."""
    lo, hi = MAGNITUDE_RANGE
    units = "check the value and its units (reduced units kT = xi = L = 1 keep numbers near 1)"

    def magnitude(where: str, v: float | None) -> None:
        if v is not None and v != 0.0 and not lo <= abs(v) <= hi:
            raise ValueError(f"{where} = {v:g} lies outside {_fmt_range(MAGNITUDE_RANGE)}; {units}")

    bath = spec.bath
    if bath is not None:
        magnitude("bath.kT", bath.kT)
        magnitude("bath.xi", bath.xi)
        magnitude("bath.xi_axial", bath.xi_axial)
    else:
        magnitude("drag", spec.drag)
    for i, f in enumerate(spec.filaments):
        m = f.material
        where = f"filaments[{i}] ({f.id!r}).material"
        L = sum(f.segment_lengths())
        if bath is not None:
            g = m.EI / (bath.kT * L)
            if not EI_KT_L_RANGE[0] <= g <= EI_KT_L_RANGE[1]:
                raise ValueError(
                    f"{where}.EI = {m.EI:g} gives EI / (kT L) = {g:.3g} (kT = {bath.kT:g}, "
                    f"L = {L:g}), outside {_fmt_range(EI_KT_L_RANGE)}: "
                    + (
                        "the thermal deflections would be below 1e-5 L, which float64 cannot "
                        "resolve next to the coordinates"
                        if g > EI_KT_L_RANGE[1]
                        else "the thermal deflections would exceed the filament length by "
                        "orders of magnitude"
                    )
                    + f"; {units}, EI / (kT L) being the persistence length over L"
                )
        for key in ("EI", "EA", "GJ", "twist_bend"):
            magnitude(f"{where}.{key}", getattr(m, key))
        if m.EA is not None:
            g = m.EA * L**2 / m.EI
            if not EA_L2_EI_RANGE[0] <= g <= EA_L2_EI_RANGE[1]:
                raise ValueError(
                    f"{where}.EA = {m.EA:g} gives EA L^2 / EI = {g:.3g} (L = {L:g}), outside "
                    f"{_fmt_range(EA_L2_EI_RANGE)}: "
                    + (
                        "the stiffness matrix would be too ill-conditioned for float64 "
                        "(drop EA for an inextensible filament)"
                        if g > EA_L2_EI_RANGE[1]
                        else "no slender rod is softer in stretching than in bending"
                    )
                    + f"; {units}"
                )
        if m.GJ is not None:
            g = m.GJ / m.EI
            if not GJ_EI_RANGE[0] <= g <= GJ_EI_RANGE[1]:
                raise ValueError(
                    f"{where}.GJ = {m.GJ:g} gives GJ / EI = {g:.3g}, outside "
                    f"{_fmt_range(GJ_EI_RANGE)}; {units}"
                )
    vectors = [(f"supports[{i}].displacement", s_) for i, s_ in enumerate(spec.supports)]
    vectors += [(f"loads[{i}]", ld) for i, ld in enumerate(spec.loads)]
    for where, item in vectors:
        for key in ("displacement", "q", "force", "moment", "rotation"):
            v = getattr(item, key, None)
            comps = [] if v is None else (v if isinstance(v, list) else [v])
            big = max((abs(c) for c in comps), default=0.0)
            if big > hi:
                raise ValueError(
                    f"{where.split('.')[0]}.{key} has a component {big:g} beyond {hi:g}; {units}"
                )


def _read_text(source: str | Path) -> str:
    if isinstance(source, Path):
        return _read_file(source)
    if "\n" not in source and len(source) < 4096:
        p = Path(source)
        if p.suffix in (".yaml", ".yml", ".json") or p.exists():
            if not p.exists():
                raise SceneError(f"scene file {source!r} does not exist")
            return _read_file(p)
    return source


def _read_file(p: Path) -> str:
    """The text of scene file ``p``; a directory or an unreadable file is a SceneError in plain
    words (not the operating system's errno text)."""
    if p.is_dir():
        raise SceneError(
            f"{str(p)!r} is a directory, not a scene file; give the scene's YAML file (e.g. "
            f"{p / 'scene.yaml'})"
        )
    try:
        return p.read_text()
    except OSError as e:
        raise SceneError(
            f"scene file {str(p)!r} cannot be read ({(e.strerror or str(e)).lower()}); check its "
            "permissions"
        ) from None
