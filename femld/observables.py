"""Observables: functions of the full displacement of every ensemble member.

Each observable maps ``x`` of shape (B, n_full) to one value per member, shape (B,).  Averages
over time and ensemble, and their standard errors, are the simulation's business.

Built-ins (scene names):

``midpoint_w2``
    squared transverse deflection of the node nearest the middle of the filament, measured from
    the undeformed centreline along the local normal; in 3D the mean over both normals.
``midpoint_deflection``
    signed transverse deflection of that node (first normal in 3D).
``end_to_end``
    distance between the filament's end nodes in the deformed configuration.  On the linear
    (inextensible, small-deflection) path the axial displacements are eliminated, so the ends
    keep their reference axial positions and the transverse deflections only add to the
    distance: ``end_to_end >= L`` there (by ``~ (w_end - w_start)^2 / (2 L)``), although a real
    inextensible filament has ``end_to_end <= L``.  The small-deflection model does not conserve
    arc length; give ``material.EA`` for a model whose end-to-end distance shortens as the
    filament bends (e.g. a cantilever: there the linear tip deflection grows without the tip
    moving back).
``energy``
    elastic energy (bending, plus stretching when EA is given) of the filament or the model.
``axial_force``
    axial force averaged along the filament (element-length weighted), positive in compression,
    ``F = -EA eps`` (needs ``material.EA``).

The three above measure one filament.  In a scene with several filaments they need its id
(``observe: [{name: midpoint_w2, filament: f2}]``, summary key ``midpoint_w2[f2]``); without
one, compiling the observables fails with a :class:`~femld.model.ModelError` listing the
filament ids (it used to measure the first filament silently).  ``energy`` and
``axial_force`` without a filament cover the whole model.

Simple shear (scenes with ``model.shear``):

``shear_force``
    ``F``: the x-force the rigid plate exerts on the network to hold it at ``Delta = gamma H``
    (the sum of the internal forces minus external loads over the plate nodes' x-DOFs);
    positive when the network resists positive shear.  [force]
``shear_stress``
    ``tau = F / H^2``, the paper's definition for its square box (``H = 3L``).  In 2D the
    stress per unit length of the plate is ``F / W``; for a square box the two differ by the
    factor ``H``.  [force / length^2]
``nonaffinity``
    Eq. 19: ``Afn = (1/N) sum_k |dr_k - dr_aff,k| / |dr_aff,k|`` over the N nodes strictly
    between the bottom and the plate, with ``dr_aff = (gamma (y - y_b), 0)``.  Dimensionless;
    0 for an affine deformation, NaN at ``gamma = 0``.  Evaluated on the instantaneous state
    (time averages of it include thermal excursions; the strain sweep also reports the
    non-affinity of the time-averaged displacement).

Periodic cells (scenes with ``model.periodic``), per unit area in 2D, per unit volume in 3D:

``stress_xy``, ``stress_xx``, ``stress_yy`` (3D also ``stress_zz``, ``stress_xz``, ``stress_yz``)
    the virial (configurational) stress ``sigma_ab = (1/V) sum_e g_{e,a} (r_2 - r_1)_b``, with
    ``g_e`` the force an element needs at its second end (``dU_e/dx_2``, tension positive) and
    ``r_2 - r_1`` its current chord, images unwrapped.  ``stress_xy`` is the Lees--Edwards shear
    stress: at a static equilibrium it equals ``(1/V) dU/dgamma`` exactly (simple shear keeps
    the cell area, and the first Piola and Cauchy xy components coincide).  The ideal term
    ``n kT / V`` of free Brownian nodes is not included.  [energy / length^dim]
``pressure``
    ``-tr(sigma) / dim`` (positive when the network pushes outward).

Zero-variance estimators (``observe: [{name: shear_force, estimator: zero-variance}]``, summary
key ``shear_force:zv``, ``energy[f1]:zv`` with a filament): the observable plus the Stein
control variate ``r(q) . y`` of :class:`femld.estimators.ZeroVariance`, ``r = f - P^T grad U``
the reduced residual and ``y = K_t(q0)^-1 grad_q O(q0)`` fixed at the athermal equilibrium
``q0``.  Same mean as the observable under exact sampling of ``exp(-U_eff / kT)``, with the
harmonic part of its fluctuation removed (for ``shear_force`` on a thermal network the variance
falls by the inverse of the relative anharmonicity, thousands of times at small ``kT``; an
observable whose gradient vanishes at ``q0``, such as the energy of a network without external
loads, keeps its quadratic fluctuation).  Valid for exact stationary sampling only: the
``metropolis`` integrator, or linear models under ``implicit`` with consistent noise and
``theta = 1/2`` or ``stationary: exact``; under a biased integrator (``euler-maruyama``,
``implicit`` on nonlinear models) the mean shifts by the integrator's bias of ``<r . y>``
(:func:`femld.estimators.zero_variance_valid` says which).  Every observable that is a smooth
function of ``x`` has one; an observable may give its gradient ``grad(model, q, fi)`` in reduced
coordinates (``energy``, ``shear_force``, ``shear_stress``, ``midpoint_deflection``,
``midpoint_w2``, the ``stress_*`` components and ``pressure`` do), otherwise central finite
differences at ``q0`` are used.  The set-up (one
static solve, one tangent factorisation, one solve per observable) runs once per compile.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import registry
from .errors import ModelError
from .estimators import AthermalExpansion, ZeroVariance

__all__ = [
    "Observable",
    "midpoint_selectors",
    "compile_observables",
    "evaluate",
    "plate_force",
    "nonaffinity",
    "stress_tensor",
]


@dataclass(frozen=True)
class Observable:
    """A registered observable: ``fn(model, x, filament_index_or_None) -> (B,)``.

    ``grad(model, q, filament_index_or_None) -> (n_red,)``, when given, is the exact gradient
    ``dO/dq`` at one reduced state ``q`` (n_red,), used by the zero-variance estimator; without
    it the estimator differentiates ``fn`` by central finite differences.
    """

    name: str
    fn: Callable
    needs_ea: bool = False
    doc: str = ""
    needs_shear: bool = False
    grad: Callable | None = None
    #: measures one filament: a scene with several filaments must name it
    per_filament: bool = False
    #: needs a periodic cell (``model.periodic``); 3: a 3D one
    needs_periodic: int = 0


def _reg(
    name: str,
    needs_ea: bool = False,
    needs_shear: bool = False,
    grad=None,
    per_filament=False,
    needs_periodic: int = 0,
):
    def deco(fn):
        registry.observables.register(name)(
            Observable(
                name,
                fn,
                needs_ea,
                fn.__doc__ or "",
                needs_shear,
                grad,
                per_filament,
                needs_periodic,
            )
        )
        return fn

    return deco


def _reduce_full(model, gx: np.ndarray) -> np.ndarray:
    """Gradient in reduced coordinates ``P^T g`` of a full-DOF gradient ``g`` (n_full,)."""
    return np.asarray(model.P.T @ gx)


def _reduce_element(model, ge: np.ndarray) -> np.ndarray:
    """``G^T g`` for a gradient ``g`` (n_el, 2 nd) with respect to the element DOFs."""
    return np.asarray(model.element_gather.T @ ge.ravel())


def _fil(model, fi):
    return model.filaments[0 if fi is None else fi]


def _node_normals(model, fi) -> list[np.ndarray]:
    m = _fil(model, fi)
    j = m.mid_index
    normals = model.elements.transverse_directions()
    es = [m.elements[k] for k in (j - 1, j) if 0 <= k < len(m.elements)]
    out = []
    for a in range(normals.shape[1]):
        v = normals[es, a].sum(axis=0)
        out.append(v / np.linalg.norm(v))
    return out


def midpoint_selectors(model, fi=None) -> list[np.ndarray]:
    """Full-length vectors ``a`` with ``w = a . x`` for each transverse direction at midpoint."""
    m = _fil(model, fi)
    node = m.nodes[m.mid_index]
    nd = model.node_dofs
    trans = np.array(model.elements.translation_dofs)
    out = []
    for nrm in _node_normals(model, fi):
        a = np.zeros(model.n_full)
        a[node * nd + trans] = nrm
        out.append(a)
    return out


def _midpoint_w2_grad(model, q, fi):
    A = np.stack(midpoint_selectors(model, fi), axis=1)
    w = model.full(q) @ A
    return _reduce_full(model, A @ (2.0 * w / A.shape[1]))


@_reg("midpoint_w2", grad=_midpoint_w2_grad, per_filament=True)
def _midpoint_w2(model, x, fi):
    """Mean square transverse deflection of the midpoint node (per transverse direction)."""
    A = np.stack(midpoint_selectors(model, fi), axis=1)
    return np.mean((x @ A) ** 2, axis=-1)


def _midpoint_deflection_grad(model, q, fi):
    return _reduce_full(model, midpoint_selectors(model, fi)[0])


@_reg("midpoint_deflection", grad=_midpoint_deflection_grad, per_filament=True)
def _midpoint_deflection(model, x, fi):
    """Signed transverse deflection of the midpoint node."""
    return x @ midpoint_selectors(model, fi)[0]


@_reg("end_to_end", per_filament=True)
def _end_to_end(model, x, fi):
    """End-to-end distance of the deformed filament.

    On the linear (inextensible, small-deflection) path it can exceed the contour length ``L``:
    the axial displacements are eliminated, so bending does not pull the ends together (see the
    module docstring); give ``material.EA`` where the shortening matters.
    """
    m = _fil(model, fi)
    nd = model.node_dofs
    trans = np.array(model.elements.translation_dofs)
    a, b = m.nodes[0], m.nodes[-1]
    # the filament's own (unwrapped) end points: in a periodic cell an end may be welded to a
    # node of the image cell
    R = model.filament_reference(fi if fi is not None else 0)
    ra = R[0] + x[..., a * nd + trans]
    rb = R[-1] + x[..., b * nd + trans]
    return np.linalg.norm(rb - ra, axis=-1)


def _elements_of(model, fi):
    return slice(None) if fi is None else model.filaments[fi].elements


def _energy_grad(model, q, fi):
    # dU/dx_e is the element internal force; elements outside the filament contribute nothing
    fe = model.elements.internal_force(model.element_dofs(model.full(q)))
    mask = np.zeros(model.n_elements)
    mask[_elements_of(model, fi)] = 1.0
    return _reduce_element(model, fe * mask[:, None])


@_reg("energy", grad=_energy_grad)
def _energy(model, x, fi):
    """Elastic energy of the filament (or of the whole model when no filament is named)."""
    return model.elements.energy(model.element_dofs(x))[..., _elements_of(model, fi)].sum(-1)


@_reg("axial_force", needs_ea=True)
def _axial_force(model, x, fi):
    """Length-weighted mean axial force, positive in compression."""
    sel = _elements_of(model, fi)
    el = model.elements
    eps = el.axial_strain(model.element_dofs(x))[..., sel]
    w = el.length[sel] * el.EA[sel]
    return -(eps @ w) / el.length[sel].sum()


def plate_force(model, x: np.ndarray) -> np.ndarray:
    """x-force on the shear plate for full displacements ``x`` (..., n_full) -> (...)."""
    sel = model.plate_selector
    fe = model.elements.internal_force(model.element_dofs(x))
    g = fe.reshape(fe.shape[:-2] + (-1,)) @ sel
    return g - model.plate_load


def _plate_force_grad(model, q) -> np.ndarray:
    """``dF/dq``: the plate rows of the element tangents, ``G^T (K_e sel_e)`` (K_e symmetric)."""
    Ke = model.elements.tangent_stiffness(model.element_dofs(model.full(q)))
    sel = model.plate_selector.reshape(model.n_elements, -1)
    return _reduce_element(model, np.einsum("eij,ei->ej", Ke, sel))


@_reg("shear_force", needs_shear=True, grad=lambda model, q, fi: _plate_force_grad(model, q))
def _shear_force(model, x, fi):
    """x-force the plate exerts on the network (simple shear)."""
    return plate_force(model, x)


@_reg(
    "shear_stress",
    needs_shear=True,
    grad=lambda model, q, fi: _plate_force_grad(model, q) / model.shear.height**2,
)
def _shear_stress(model, x, fi):
    """Shear stress tau = F / H^2 (simple shear, the paper's convention)."""
    return plate_force(model, x) / model.shear.height**2


def nonaffinity(model, x: np.ndarray, gamma: float | None = None) -> np.ndarray:
    """Eq. 19 for full displacements ``x`` (..., n_full); NaN when ``gamma`` is 0."""
    sh = model._need_shear()
    g = sh.gamma if gamma is None else gamma
    nodes = model.interior_shear_nodes
    nd = model.node_dofs
    u = np.stack([x[..., nodes * nd + a] for a in range(model.dimension)], axis=-1)
    aff = np.zeros(u.shape[-2:])
    aff[:, 0] = g * (model.X[nodes, 1] - sh.y_bottom)
    if g == 0.0 or len(nodes) == 0:
        return np.full(u.shape[:-2], np.nan)
    return (np.linalg.norm(u - aff, axis=-1) / np.abs(aff[:, 0])).mean(axis=-1)


@_reg("nonaffinity", needs_shear=True)
def _nonaffinity(model, x, fi):
    """Non-affinity Afn of Eq. 19 (simple shear)."""
    return nonaffinity(model, x)


def stress_tensor(model, x: np.ndarray) -> np.ndarray:
    """Virial stress ``sigma_ab = (1/V) sum_e g_{e,a} (r_2 - r_1)_b`` (..., dim, dim) of full
    displacements ``x`` (..., n_full) in a periodic cell [energy / length^dim].

    ``g_e = dU_e / dx_2`` is the translational force at an element's second end (the first end
    carries ``-g_e`` by translation invariance) and ``r_2 - r_1`` the current chord with the
    images unwrapped (reference chord plus the displacement difference, offsets included).
    """
    geo = model.periodic
    if geo is None:
        raise ModelError(
            "the stress tensor needs a periodic cell, whose volume defines it; add "
            "model.periodic: {box: [...]} to the scene"
        )
    el = model.elements
    nd = model.node_dofs
    t = np.asarray(el.translation_dofs)
    xe = model.element_dofs(x)
    fe = el.internal_force(xe)
    g = fe[..., nd + t]
    chord = (el.X2 - el.X1) + xe[..., nd + t] - xe[..., t]
    return np.einsum("...ea,...eb->...ab", g, chord) / geo.volume


def stress_gradient(model, q: np.ndarray, a: int, b: int) -> np.ndarray:
    """Exact ``d sigma_ab / dq`` (n_red,) at one reduced state ``q``: element by element
    ``(1/V) [K_e[row g_2a] chord_b + g_2a (e_{2b} - e_{1b})]``, gathered to the free DOFs."""
    el = model.elements
    nd = model.node_dofs
    t = np.asarray(el.translation_dofs)
    xe = model.element_dofs(model.full(np.asarray(q, float)))
    Ke = el.tangent_stiffness(xe)
    g = el.internal_force(xe)[:, nd + t[a]]
    chord = (el.X2 - el.X1)[:, b] + xe[:, nd + t[b]] - xe[:, t[b]]
    ge = Ke[:, nd + t[a], :] * chord[:, None]
    ge[:, nd + t[b]] += g
    ge[:, t[b]] -= g
    return _reduce_element(model, ge) / model.periodic.volume


_AXES = "xyz"


def _stress_component(a: int, b: int):
    def fn(model, x, fi):
        return stress_tensor(model, x)[..., a, b]

    fn.__doc__ = f"Virial stress sigma_{_AXES[a]}{_AXES[b]} (periodic cell) [energy / volume]."
    return fn


for _a, _b in ((0, 1), (0, 0), (1, 1), (2, 2), (0, 2), (1, 2)):
    _reg(
        f"stress_{_AXES[_a]}{_AXES[_b]}",
        needs_ea=True,
        needs_periodic=3 if 2 in (_a, _b) else 2,
        grad=lambda model, q, fi, _a=_a, _b=_b: stress_gradient(model, q, _a, _b),
    )(_stress_component(_a, _b))


@_reg(
    "pressure",
    needs_ea=True,
    needs_periodic=2,
    grad=lambda model, q, fi: (
        -sum(stress_gradient(model, q, k, k) for k in range(model.dimension)) / model.dimension
    ),
)
def _pressure(model, x, fi):
    """Configurational pressure -tr(sigma)/dim (periodic cell) [energy / volume]."""
    s = stress_tensor(model, x)
    return -np.trace(s, axis1=-2, axis2=-1) / model.dimension


@dataclass(frozen=True)
class BoundObservable:
    """An observable resolved against a model; ``control`` adds the zero-variance term."""

    key: str
    obs: Observable
    filament_index: int | None
    control: ZeroVariance | None = None

    def __call__(self, model, x):
        v = self.obs.fn(model, x, self.filament_index)
        if self.control is not None:
            v = np.asarray(v, float) + self.control.correction(x)
        return v


def compile_observables(model, specs) -> list[BoundObservable]:
    """Resolve scene observable specs against a model (checks EA needs and filament names).

    Specs with ``estimator: zero-variance`` get a :class:`~femld.estimators.ZeroVariance`
    control; the athermal equilibrium and the tangent factorisation they share are computed
    once, on the first such spec.
    """
    ids = [m.id for m in model.filaments]
    out = []
    expansion = None
    for s in specs:
        obs = registry.observables.get(s.name)
        if obs.needs_ea and model.linear:
            raise ModelError(
                f"observe: {s.name} needs an extensible model; give material.EA to the "
                "filaments or drop the observable"
            )
        if obs.needs_shear and model.shear is None:
            raise ModelError(
                f"observe: {s.name} is a simple-shear observable; add model.shear: "
                "{gamma: ...} to the scene or drop the observable"
            )
        if obs.needs_periodic and (model.periodic is None or model.dimension < obs.needs_periodic):
            raise ModelError(
                f"observe: {s.name} is a stress of a periodic cell"
                + (" in 3D" if obs.needs_periodic == 3 else "")
                + "; add model.periodic: {box: [...]} to the scene"
                + (" (and use dimension: 3)" if obs.needs_periodic == 3 else "")
                + " or drop the observable"
            )
        if obs.per_filament and s.filament is None and len(ids) > 1:
            raise ModelError(
                f"observe: {s.name} measures one filament and the model has {len(ids)} ("
                + ", ".join(ids[:8])
                + (", ..." if len(ids) > 8 else "")
                + f"); name it, e.g. observe: [{{name: {s.name}, filament: {ids[0]}}}] (one "
                "entry per filament to measure)"
            )
        fi = None if s.filament is None else ids.index(s.filament)
        control = None
        if getattr(s, "estimator", "plain") == "zero-variance":
            if expansion is None:
                expansion = AthermalExpansion(model, s.key)
            control = ZeroVariance(
                expansion,
                lambda x, obs=obs, fi=fi: obs.fn(model, x, fi),
                None if obs.grad is None else (lambda q, obs=obs, fi=fi: obs.grad(model, q, fi)),
                key=s.key,
            )
        out.append(BoundObservable(s.key, obs, fi, control))
    return out


def evaluate(model, bound: list[BoundObservable], x: np.ndarray) -> dict[str, np.ndarray]:
    """Evaluate bound observables on full displacements ``x`` (B, n_full)."""
    return {b.key: np.asarray(b(model, x), float) for b in bound}
