r"""Simple shear of filament networks: linear modulus, strain sweeps, regime transitions.

The protocol (scene key ``model.shear``, :class:`femld.scene.SimpleShear`): nodes on the
bottom edge clamped, nodes on the top edge attached to a rigid plate displaced by
``Delta = gamma H`` along x, lateral sides free.  The source paper starts each strain level
from the affinely sheared network; :func:`strain_sweep` draws its thermal runs from the
equilibrium at each strain by default (``start``).

Quantities (units of the scene; reduced units ``kT = xi = L = 1`` in the examples):

* plate force ``F`` [force]: what the plate exerts on the network to hold it at ``Delta``;
* shear stress ``tau = <F> / H^2`` [force / length^2], the paper's convention for its square
  ``3L x 3L`` box;
* linear modulus ``G0 = tau / gamma`` of the zero-temperature linear response, i.e. the
  stiffness matrix at the stress-free reference state: ``K q = -P^T K_full x0`` with
  ``x0`` the plate displacement.  Exact for ``gamma -> 0`` (no time stepping, no Newton);
* non-affinity ``Afn`` (Eq. 19) of the (time- and ensemble-) averaged displacement.

:func:`strain_sweep` runs every strain level with thermal noise (the scene's bath and
integrator) and without (static Newton equilibrium with continuation from the previous level)
and returns a :class:`ShearTable` (``gamma, tau, tau_sem, afn, tau_athermal, afn_athermal``,
the ratios to ``G0``, and ``tau_zv, tau_zv_sem, acceptance, afn_sem``).  Thermal levels run with an
exact sampler (``integrator: metropolis``, the default of :func:`femld.networks.paper_scene`)
also give the zero-variance estimate ``tau_zv`` of the same average: the plate force plus a
Stein control variate of zero mean under ``exp(-U_eff / kT)``, which removes the harmonic part
of its thermal fluctuation (:class:`femld.estimators.ZeroVariance`), so ``tau_zv_sem`` is one to
two orders of magnitude below ``tau_sem``.  With a biased integrator (``implicit`` on a network)
the ``tau_zv`` columns are NaN and the table's ``meta["warnings"]`` says why.
"""

from __future__ import annotations

import csv
import io
import json
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from .. import registry
from ..errors import ModelError
from ..estimators import AthermalExpansion, ZeroVariance
from ..linalg import sparse_lu
from ..model import Model, as_spec
from ..observables import BoundObservable, nonaffinity, plate_force, stress_tensor
from ..reporters.base import Reporter
from ..scene import ModelSpec, Scene, SimpleShear

__all__ = [
    "sheared",
    "linear_modulus",
    "athermal_response",
    "ShearPoint",
    "ShearTable",
    "strain_sweep",
    "regime_transitions",
    "differential_modulus",
    "ShearProtocol",
    "PlateShear",
    "LeesEdwardsShear",
    "shear_protocol",
]


class ShearProtocol(ABC):
    """How a network is sheared: the plate of ``model.shear`` (:class:`PlateShear`) or the
    Lees--Edwards strain of a periodic cell (:class:`LeesEdwardsShear`).  :func:`shear_protocol`
    picks it once from the spec; the sweep, the continuation and the thermal levels ask it
    instead of branching on ``model.periodic``.

    ``tau = F / H^2`` in both: ``F`` the plate force, or ``sigma_xy Ly^2`` in a cell, ``H`` the
    box height or the cell's ``Ly``."""

    #: the observable a thermal level samples
    stress_key: str
    #: the strain at which one compile gives the modulus, the height and the checks
    unit_strain: float

    @abstractmethod
    def sheared(self, spec: ModelSpec, gamma: float, **shear: Any) -> ModelSpec:
        """``spec`` at strain ``gamma`` under this protocol (``shear``: plate keys)."""

    @abstractmethod
    def height(self, model: Model) -> float:
        """``H`` of ``tau = F / H^2``."""

    @abstractmethod
    def force(self, model: Model, x: np.ndarray) -> np.ndarray:
        """``F`` of full states ``x`` (..., n_full)."""

    @abstractmethod
    def to_force(self, model: Model) -> float:
        """``F`` per unit of the sampled :attr:`stress_key` observable."""

    @abstractmethod
    def nonaffinity(self, model: Model, x: np.ndarray) -> np.ndarray:
        """Eq. 19 of full states ``x`` (NaN where the protocol has no clamped bottom)."""

    @abstractmethod
    def continuation_guess(self, model: Model, x_from: np.ndarray, dgamma: float) -> np.ndarray:
        """A full state at the next strain from the last level's ``x_from``."""

    @abstractmethod
    def needs_model(self, model: Model, gamma: float | None) -> bool:
        """True when ``model`` is not already at ``gamma`` under this protocol."""

    @abstractmethod
    def needs_spec(self, spec: ModelSpec, gamma: float | None) -> bool:
        """True when ``spec`` is to be sheared to ``gamma`` (0 if None) before compiling."""


class PlateShear(ShearProtocol):
    """The paper's protocol: clamped bottom, the top plate moved by ``gamma H``."""

    stress_key = "shear_force"
    unit_strain = 1.0  # x0 carries Delta = H on the plate: the linear solve gives G0

    def sheared(self, spec, gamma, **shear):
        base = spec.shear.model_dump() if spec.shear is not None else {}
        base.update(shear)
        base["gamma"] = float(gamma)
        return spec.model_copy(update={"shear": SimpleShear(**base)})

    def height(self, model):
        return model.shear.height

    def force(self, model, x):
        return plate_force(model, x)

    def to_force(self, model):
        return 1.0

    def nonaffinity(self, model, x):
        return nonaffinity(model, x)

    def continuation_guess(self, model, x_from, dgamma):
        return x_from + model.affine_displacement(dgamma)

    def needs_model(self, model, gamma):
        return model.shear is None or (gamma is not None and model.shear.gamma != gamma)

    def needs_spec(self, spec, gamma):
        return gamma is not None or spec.shear is None


class LeesEdwardsShear(ShearProtocol):
    """A periodic cell sheared through its Lees--Edwards strain ``periodic.gamma``."""

    stress_key = "stress_xy"
    unit_strain = 0.0

    def sheared(self, spec, gamma, **shear):
        if shear:
            raise ModelError(
                f"model.periodic: the periodic cell has no plate protocol ({', '.join(shear)}"
                "); its strain is model.periodic.gamma"
            )
        return spec.model_copy(
            update={"periodic": spec.periodic.model_copy(update={"gamma": float(gamma)})}
        )

    def height(self, model):
        return model.periodic.box[1]

    def force(self, model, x):
        return stress_tensor(model, x)[..., 0, 1] * self.height(model) ** 2

    def to_force(self, model):
        return self.height(model) ** 2

    def nonaffinity(self, model, x):
        # Eq. 19 measures displacements from the clamped bottom, which a cell does not have
        return np.full(np.shape(x)[:-1], np.nan)

    def continuation_guess(self, model, x_from, dgamma):
        return x_from  # the cell's images carry the strain; the nodes start where they were

    def needs_model(self, model, gamma):
        return gamma is not None and model.spec.periodic.gamma != gamma

    def needs_spec(self, spec, gamma):
        return gamma is not None


def shear_protocol(network) -> ShearProtocol:
    """The shear protocol of ``network`` (ModelSpec, Scene or Model): Lees--Edwards for a
    periodic cell, the plate otherwise (added at strain 0 where the spec has none)."""
    return _LEES_EDWARDS if as_spec(network).periodic is not None else _PLATE


_PLATE, _LEES_EDWARDS = PlateShear(), LeesEdwardsShear()


def sheared(spec: ModelSpec, gamma: float, **shear: Any) -> ModelSpec:
    """``spec`` at strain ``gamma``: the simple-shear protocol's (other keys kept), or the
    Lees--Edwards strain ``periodic.gamma`` of a periodic cell (``shear`` keys refused)."""
    return shear_protocol(spec).sheared(spec, gamma, **shear)


def _model(obj, gamma: float | None = None) -> Model:
    """``obj`` compiled at strain ``gamma`` under its protocol (the plate added at 0 where the
    spec has none; ``gamma`` None: as it is)."""
    proto = shear_protocol(obj)
    if isinstance(obj, Model):
        if not proto.needs_model(obj, gamma):
            return obj
        g = 0.0 if gamma is None else gamma
        return Model.from_spec(proto.sheared(obj.spec, g))
    spec = as_spec(obj)
    if proto.needs_spec(spec, gamma):
        spec = proto.sheared(spec, 0.0 if gamma is None else gamma)
    return Model.from_spec(spec)


def _height(model: Model) -> float:
    """``H``: the box height of the plate protocol, the cell's ``Ly`` of a periodic one."""
    return shear_protocol(model).height(model)


def _force(model: Model, x: np.ndarray) -> np.ndarray:
    """``F`` with ``tau = F / H^2``: the plate force, or ``sigma_xy Ly^2`` in a periodic cell
    (``sigma_xy`` the virial shear stress, :func:`femld.observables.stress_tensor`)."""
    return shear_protocol(model).force(model, x)


def _stress_key(model: Model) -> str:
    """The observable a thermal level samples: the plate force, or the virial ``stress_xy``."""
    return shear_protocol(model).stress_key


def _nonaffinity(model: Model, x: np.ndarray) -> np.ndarray:
    """Eq. 19 for the plate protocol; NaN in a periodic cell (no clamped bottom)."""
    return shear_protocol(model).nonaffinity(model, x)


def linear_modulus(network) -> float:
    """Zero-temperature linear shear modulus ``G0 = F / (gamma H^2)``.

    Parameters
    ----------
    network : ModelSpec, Scene or Model
        A network scene; the shear protocol is added when it has none.  A periodic cell
        (``model.periodic``) gives :func:`femld.networks.periodic.periodic_modulus` at
        ``gamma = 0``.

    Returns
    -------
    float
        ``G0`` in the units of ``tau`` (force / length^2).  The reference tangent is the
        linear stiffness (the reference state is stress-free), so this is the exact limit
        ``lim_{gamma -> 0} tau / gamma`` of the athermal response.
    """
    if isinstance(shear_protocol(network), LeesEdwardsShear):
        from .periodic import periodic_modulus

        return periodic_modulus(_model(network, 0.0))
    model = _model(network, PlateShear.unit_strain)  # x0 carries Delta = H on the plate
    K = model.K.tocsc()
    rhs = -np.asarray(model.P.T @ (model.K_full @ model.x0))
    q = sparse_lu(K).solve(rhs)
    x = model.P @ q + model.x0
    g = model.K_full @ x
    F = float(g[model.shear.top * model.node_dofs].sum())
    return F / model.shear.height**2


def athermal_response(network, strains: Sequence[float], tol: float = 1e-9, max_halvings: int = 8):
    """Static equilibria along a strain path (continuation from one level to the next).

    Returns a list of ``(gamma, F, Afn, q)``: ``F`` the plate force (``sigma_xy Ly^2`` in a
    periodic cell, so that ``F / H^2`` is the stress in both; ``Afn`` is NaN there).  Each
    level's Newton iteration starts from the previous equilibrium plus the affine increment of
    the strain (in a periodic cell the state is already relative to the affine field, so from
    the previous equilibrium itself), which keeps large strains
    within Newton's basin; when Newton fails the strain increment is halved (up to
    ``max_halvings`` times) and the intermediate equilibria are used as stepping stones.

    Newton converges to any stationary point.  Up to :data:`femld.static.STABILITY_MAX_DOFS`
    free DOFs the
    tangent of every equilibrium is checked: at a saddle (a negative eigenvalue, e.g. a
    compressed filament that has not yet buckled sideways) the state leaves it along the
    softest mode, both ways, and descends to the lower of the two local minima, so the
    athermal curve follows stable equilibria, as a thermal (or real) network does.
    """
    from ..static import ConvergenceError, solve_static, stable_minimum

    spec = as_spec(network)
    out = []
    prev_x = None
    prev_g = 0.0

    def solve(g, x_from, g_from):
        model = _model(spec, g)
        if x_from is None:
            q0 = model.initial_q()
        else:
            x_guess = shear_protocol(model).continuation_guess(model, x_from, g - g_from)
            q0 = np.asarray(model.P.T @ (x_guess - model.x0))
        res = solve_static(model, q0=q0, tol=tol, max_iter=80)
        q = stable_minimum(model, res.q, tol)
        if q is not res.q:
            res = solve_static(model, q0=q, tol=tol, max_iter=80)
        return model, res

    for g in map(float, strains):
        target, halvings = g, 0
        while True:
            try:
                model, res = solve(target, prev_x, prev_g)
            except ConvergenceError:
                if halvings >= max_halvings:
                    raise
                halvings += 1
                target = 0.5 * (prev_g + target)
                continue
            x = model.full(res.q[None, :])
            prev_x, prev_g = x[0], target
            if target == g:
                break
            target = g  # stepping stone reached: try the level again from there
        F = float(_force(model, x)[0])
        afn = float(_nonaffinity(model, x)[0])
        out.append((g, F, afn, res.q))
    return out


class _MeanDisplacement(Reporter):
    """Accumulates each member's time-averaged full displacement after ``burn_in``."""

    def __init__(self, every: int, burn_in: float):
        super().__init__(every)
        self.burn_in = burn_in
        self.total = None
        self.count = 0

    def report(self, sim, snap) -> None:
        if snap.t + 1e-15 < self.burn_in:
            return
        self.total = snap.x.copy() if self.total is None else self.total + snap.x
        self.count += 1

    @property
    def members(self) -> np.ndarray:
        """(B, n) time averages of the members."""
        return self.total / max(self.count, 1)

    @property
    def mean(self) -> np.ndarray:
        """(n,) the ensemble and time average."""
        return self.members.mean(axis=0)


def _nonaffinity_with_error(model: Model, members: np.ndarray) -> tuple[float, float]:
    """Eq. 19 of the ensemble-mean displacement and its jackknife standard error over the
    (independent) members, ``sqrt((B - 1)/B sum_b (A_(b) - A_(.))^2)`` with ``A_(b)`` the value
    without member ``b`` (NaN with one member): Afn is a nonlinear function of the mean, so
    the error of the mean does not carry over by itself."""
    B = len(members)
    afn = float(_nonaffinity(model, members.mean(axis=0)[None, :])[0])
    if B < 2:
        return afn, float("nan")
    loo = (members.sum(axis=0)[None, :] - members) / (B - 1)
    a = _nonaffinity(model, loo)
    return afn, float(np.sqrt((B - 1) / B * np.sum((a - a.mean()) ** 2)))


#: summary key of the zero-variance plate force of a thermal level (a periodic cell's:
#: ``stress_xy:zv``, :func:`_zv_key`)
ZV_KEY = "shear_force:zv"


def _zv_key(model: Model) -> str:
    return f"{_stress_key(model)}:zv"


#: a Metropolis-adjusted level accepting fewer moves than this is named in the warnings: its
#: members hardly leave their starting draws (at 0.1 a 400-step run moves each member ~40
#: times), so its averages are mostly those of the start
LOW_ACCEPTANCE = 0.1


def _zero_variance_force(model, q0: np.ndarray) -> BoundObservable:
    r"""The plate force (``stress_xy`` in a periodic cell) with its Stein control variate,
    ``F~ = F + r(q) . y``, expanded about the athermal equilibrium ``q0`` of the level
    (:class:`~femld.estimators.ZeroVariance`); raises :class:`ModelError` where the tangent
    there is singular."""
    obs = registry.observables.get(_stress_key(model))
    control = ZeroVariance(
        # about the sweep's own continuation equilibrium: Newton from the affine start does
        # not converge at large strain (the paper network at gamma = 0.5)
        AthermalExpansion(model, _zv_key(model), q0=q0),
        lambda x: obs.fn(model, x, None),
        None if obs.grad is None else (lambda q: obs.grad(model, q, None)),
        key=_zv_key(model),
    )
    return BoundObservable(_zv_key(model), obs, None, control)


def _thermal_level(scene, model, i, q_eq, start, refine, progress, extra=()):
    """One thermal level at ``dt / 4**refine``.

    Returns ``(result, mean displacement, dt, start)``; result and mean are None when the run
    diverged (non-finite state, state out of its physical bounds, or a mean displacement more
    than ten box heights away).  ``start`` is ``equilibrium`` (every member drawn from the
    equilibrium about ``q_eq``) or ``reference`` (:meth:`Model.initial_q`); ``extra`` are bound
    observables sampled besides the plate force.
    """
    from ..api import build_integrator, build_simulation
    from ..start import initial_states
    from ..static import ConvergenceError

    factor = 4**refine
    ispec = scene.integrator.model_copy(update={"dt": scene.integrator.dt / factor})
    run = scene.run
    level_run = run.model_copy(
        update={"seed": run.seed + i, "sample_every": run.sample_every * factor, "start": start}
    )
    integ = build_integrator(model, ispec, scene.solver)
    mean = _MeanDisplacement(level_run.sample_every, run.burn_in)
    # run.start: equilibrium's draw, but about the sweep's continuation equilibrium: the
    # Simulation's own Newton solve from the affine start fails at large strain
    q0 = initial_states(model, level_run, q_eq) if start == "equilibrium" else None
    sim = build_simulation(
        scene,
        model,
        [mean],
        progress,
        integrator=integ,
        run=level_run,
        observe=[_stress_key(model)],
        start=q0,
        start_label="equilibrium" if q0 is not None else None,
        extra_observables=extra,
    )
    try:
        res = sim.run()
    except (FloatingPointError, ConvergenceError):
        # FloatingPointError covers NonFiniteError and its BoundsError (the state left its
        # physical bounds); ConvergenceError: the fast-DOF equilibrium inside a step that has
        # run away
        return None, None, ispec.dt, sim.start
    bound = 10.0 * _height(model)
    if not np.all(np.isfinite(mean.mean)) or np.abs(mean.mean).max() > bound:
        return None, None, ispec.dt, sim.start
    return res, mean, ispec.dt, res.summary["start"]


@dataclass
class ShearPoint:
    """One strain level of a sweep (NaN where a column was not computed).

    ``tau, tau_sem`` are the plain thermal average of the plate stress and its standard error,
    ``tau_zv, tau_zv_sem`` the zero-variance estimate of the same average (NaN unless the
    level's integrator samples the Boltzmann distribution exactly), ``acceptance`` the
    fraction of accepted moves of a Metropolis-adjusted integrator, ``start`` how the thermal
    runs started (the run summary's ``start``) and ``dt`` the step that was used.  ``afn`` is
    Eq. 19 of the thermal mean displacement, ``afn_sem`` its jackknife standard error over the
    members.
    """

    gamma: float
    tau: float = float("nan")
    tau_sem: float = float("nan")
    afn: float = float("nan")
    afn_sem: float = float("nan")
    tau_athermal: float = float("nan")
    afn_athermal: float = float("nan")
    tau_zv: float = float("nan")
    tau_zv_sem: float = float("nan")
    acceptance: float = float("nan")
    force: float = float("nan")
    force_sem: float = float("nan")
    force_zv: float = float("nan")
    force_zv_sem: float = float("nan")
    n_samples: int = 0
    wall_s: float = 0.0
    dt: float = float("nan")
    start: str | None = None


@dataclass
class ShearTable:
    """Result of :func:`strain_sweep`; ``G0`` from the linear response, ``H`` the height.

    ``meta`` holds the run settings, ``start`` (how the thermal runs started), ``estimator``
    (``zero-variance`` when the ``tau_zv`` column was computed, else ``plain``) and
    ``warnings`` (one line each: a zero-variance column left out because the integrator is
    biased, levels where it could not be formed, levels whose acceptance is below
    :data:`LOW_ACCEPTANCE`, levels that diverged at every step).
    """

    points: list[ShearPoint]
    G0: float
    H: float
    meta: dict[str, Any] = field(default_factory=dict)

    COLUMNS = (
        "gamma",
        "tau",
        "tau_sem",
        "afn",
        "tau_athermal",
        "afn_athermal",
        "tau_over_G0",
        "tau_athermal_over_G0",
        "tau_zv",
        "tau_zv_sem",
        "tau_zv_over_G0",
        "acceptance",
        "afn_sem",
    )

    def column(self, name: str) -> np.ndarray:
        if name.endswith("_over_G0"):
            return self.column(name.removesuffix("_over_G0")) / self.G0
        return np.array([getattr(p, name) for p in self.points], float)

    def best(self) -> tuple[np.ndarray, np.ndarray]:
        """Thermal ``(tau, sem)`` per level: the zero-variance estimate where there is one,
        the plain average elsewhere."""
        zv, zv_sem = self.column("tau_zv"), self.column("tau_zv_sem")
        has = np.isfinite(zv)
        return (
            np.where(has, zv, self.column("tau")),
            np.where(has, zv_sem, self.column("tau_sem")),
        )

    def rows(self) -> list[dict[str, float]]:
        cols = {c: self.column(c) for c in self.COLUMNS}
        return [{c: float(v[i]) for c, v in cols.items()} for i in range(len(self))]

    def __len__(self) -> int:
        return len(self.points)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(self.COLUMNS), lineterminator="\n")
        w.writeheader()
        for r in self.rows():
            w.writerow({k: f"{v:.10g}" for k, v in r.items()})
        return buf.getvalue()

    @classmethod
    def from_json(cls, text: str) -> ShearTable:
        """The table :meth:`to_json` wrote (re-plot a sweep without running it again)."""
        d = json.loads(text)
        return cls(
            points=[ShearPoint(**p) for p in d["points"]],
            G0=float(d["G0"]),
            H=float(d["H"]),
            meta=dict(d.get("meta") or {}),
        )

    def to_json(self) -> str:
        return json.dumps(
            {
                "G0": self.G0,
                "H": self.H,
                "columns": list(self.COLUMNS),
                "rows": self.rows(),
                "points": [asdict(p) for p in self.points],
                "start": self.meta.get("start"),
                "meta": self.meta,
            },
            indent=2,
            allow_nan=True,
        )

    def format(self) -> str:
        lines = [
            f"G0 = {self.G0:.6g} (linear, zero temperature), H = {self.H:g}",
            f"{'gamma':>10} {'tau/G0':>11} {'sem/G0':>10} {'zv/G0':>11} {'zv sem/G0':>10} "
            f"{'Afn':>9} {'athermal/G0':>12} {'Afn_ath':>9} {'accept':>6}",
        ]
        G0 = self.G0
        for p in self.points:
            lines.append(
                f"{p.gamma:10.4g} {p.tau / G0:11.4g} {p.tau_sem / G0:10.3g} "
                f"{p.tau_zv / G0:11.5g} {p.tau_zv_sem / G0:10.3g} {p.afn:9.4g} "
                f"{p.tau_athermal / G0:12.5g} {p.afn_athermal:9.4g} {p.acceptance:6.2f}"
            )
        return "\n".join(lines)


def _resolve_start(scene: Scene, start: str | None, thermal: bool) -> str | None:
    """``equilibrium`` or ``reference`` for the thermal levels (None without them)."""
    if not thermal:
        return None
    if start is None:
        from ..start import default_start

        start = default_start(scene.model, scene.run)
    start = "reference" if start == "affine" else start
    if start not in ("equilibrium", "reference"):
        raise ModelError(
            f"start = {start!r}: the thermal levels start from 'equilibrium' (a draw from the "
            "equilibrium at each strain) or 'reference' (alias 'affine': Model.initial_q, the "
            "affinely sheared network of a model.shear: {start: affine} scene); use one of those"
        )
    return start


def strain_sweep(
    scene: Scene,
    strains: Sequence[float],
    *,
    thermal: bool = True,
    athermal: bool = True,
    start: str | None = None,
    zero_variance: bool = True,
    max_refinements: int = 2,
    progress: bool = False,
    done: ShearTable | None = None,
    on_level: Callable[[ShearTable], None] | None = None,
) -> ShearTable:
    r"""Shear stress and non-affinity over a list of strains, with and without noise.

    Parameters
    ----------
    scene : Scene
        A network scene.  Thermal levels use its ``model.bath``, ``integrator`` and ``run``
        (``run.seed`` offset by the level index so that levels are independent); the shear
        protocol is added (or its ``gamma`` replaced) level by level.  A periodic cell
        (``model.periodic``) is strained through its Lees--Edwards ``gamma`` instead: ``tau``
        is then the virial ``stress_xy`` (its zero-variance form with an exact sampler),
        ``H`` the cell's ``Ly``, ``G0`` the periodic modulus, and the non-affinity columns are
        NaN.
    strains : sequence of float
        Strain levels ``gamma``.
    thermal, athermal : bool
        Which columns to compute: the thermal average (time after ``run.burn_in`` and the
        ensemble; ``tau_sem`` from the spread of member averages) and the zero-temperature
        static equilibrium.
    start : {"equilibrium", "reference"}, optional
        Initial state of every thermal level; default the scene's ``run.start`` or, unset,
        ``equilibrium`` (the default of runs with a bath).  ``equilibrium`` draws every member
        from the equilibrium at that strain (:mod:`femld.start`: the Laplace approximation)
        about the athermal equilibrium that the sweep computes by continuation; ``reference``
        (alias ``affine``) starts from :meth:`Model.initial_q`, the affinely sheared network
        of a ``model.shear: {start: affine}`` scene, as the paper does.  Both reach the same
        stationary state; the affine start puts axial forces ``~ EA gamma / 2`` into the
        network, a transient that ``run.burn_in`` has to cover (an unadjusted step sized for
        the thermal dynamics diverges on it beyond ``gamma ~ 1e-3``).  The start used is
        ``ShearPoint.start`` and ``meta["start"]``, from the run summaries.
    zero_variance : bool
        Estimate ``tau`` also with the zero-variance (Stein) control variate (columns
        ``tau_zv``, ``tau_zv_sem``): the plate force plus ``r(q) . y``, ``y = K_t(q0)^-1
        grad F(q0)`` about the level's athermal equilibrium ``q0``, of zero mean under
        ``exp(-U_eff / kT)``.  Done only where that identity holds, i.e. when
        :func:`femld.estimators.zero_variance_valid` accepts the integrator (``metropolis``
        samples exactly); otherwise the ``tau_zv`` columns stay NaN and ``meta["warnings"]``
        says why.
    max_refinements : int
        A thermal level whose run goes non-finite or leaves its physical bounds, or whose mean
        displacement leaves the box by more than ten box heights, is run again with the time
        step divided by 4 (and ``sample_every`` multiplied by 4), up to this many times;
        ``ShearPoint.dt`` records the step that was used, and a level that diverges at every
        step stays NaN.
    done : ShearTable, optional
        The partial table of an interrupted sweep of the same scene and strains (``meta
        ["complete"]`` False): its finished thermal levels (``meta["thermal_done"]``) are
        taken as they are, the others run.  Each level has its own seed (``run.seed + i``) and
        the athermal continuation is recomputed, so the result is the uninterrupted sweep's.
    on_level : callable, optional
        Called with the table so far (``meta["complete"]`` False) after every thermal level:
        the command line writes it, so an interrupt keeps the finished levels.

    Returns
    -------
    ShearTable
        ``tau = <F> / H^2`` [force / length^2] plain (``tau``, ``tau_sem``) and zero-variance
        (``tau_zv``, ``tau_zv_sem``), Metropolis ``acceptance``, non-affinity, and the athermal
        columns.
    """
    from ..api import build_integrator
    from ..estimators import zero_variance_valid

    if thermal:
        missing = [k for k in ("integrator", "run") if getattr(scene, k) is None]
        if scene.model.bath is None:
            missing.append("model.bath")
        if missing:
            raise ModelError(
                f"a thermal strain sweep needs {', '.join(missing)} in the scene; add them or "
                "ask for the athermal response only"
            )
    start = _resolve_start(scene, start, thermal)
    strains = [float(g) for g in strains]
    # one compile serves G0, the height and the checks (a periodic cell: at gamma = 0)
    unit = _model(scene.model, shear_protocol(scene).unit_strain)
    G0 = linear_modulus(unit)
    H = _height(unit)
    points = [ShearPoint(gamma=g) for g in strains]
    warnings: list[str] = []
    use_zv = False
    if thermal and zero_variance:
        # validity depends on the integrator and the model's path and noise, not on gamma
        why = zero_variance_valid(unit, build_integrator(unit, scene.integrator))
        use_zv = why is None
        if why:
            warnings.append(f"no tau_zv column: {why}")
    equilibria: list[np.ndarray | None] = [None] * len(strains)
    athermal_wall = 0.0
    if athermal or (thermal and (start == "equilibrium" or use_zv)):
        t0 = time.perf_counter()
        # static solves use no bath; a cell with Brownian rigid modes keeps it, because it
        # compiles only with axial drag (and its equilibria keep the thermal levels' DOFs)
        pc = scene.model.periodic
        brownian = pc is not None and pc.rigid_modes == "brownian"
        cold = scene.model if brownian else scene.model.model_copy(update={"bath": None})
        for k, (p, (_, F, afn, q)) in enumerate(
            zip(points, athermal_response(cold, strains), strict=True)
        ):
            if athermal:
                p.tau_athermal = F / H**2
                p.afn_athermal = afn
            equilibria[k] = q
        athermal_wall = time.perf_counter() - t0
    thermal_done: list[int] = []
    if done is not None:
        _check_resumable(done, strains)
        for i in done.meta.get("thermal_done", []):
            for f in THERMAL_FIELDS:
                setattr(points[i], f, getattr(done.points[i], f))
            thermal_done.append(i)
        warnings += [w for w in done.meta.get("warnings", []) if w not in warnings]

    def snapshot(complete: bool) -> ShearTable:
        return _table(
            scene,
            points,
            G0,
            H,
            warnings,
            use_zv,
            athermal_wall,
            thermal,
            complete,
            sorted(thermal_done),
        )

    if thermal:
        for i, p in enumerate(points):
            if i in thermal_done:
                continue
            t0 = time.perf_counter()
            model = _model(scene.model, p.gamma)
            extra = []
            if use_zv:
                try:
                    extra.append(_zero_variance_force(model, equilibria[i]))
                except ModelError as e:  # singular tangent (a buckling point): plain only
                    warnings.append(f"gamma = {p.gamma:g}: no tau_zv: {e}")
            for refine in range(max_refinements + 1):
                res, mean, dt, p.start = _thermal_level(
                    scene, model, i, equilibria[i], start, refine, progress, extra
                )
                if res is not None:
                    break
            p.wall_s = time.perf_counter() - t0
            p.dt = dt
            if res is None:  # diverged at every step size: the level stays NaN
                warnings.append(
                    f"gamma = {p.gamma:g}: the thermal run diverged down to dt = {dt:.3g}; "
                    "its columns are NaN"
                )
                thermal_done.append(i)
                if on_level is not None:
                    on_level(snapshot(False))
                continue
            obs = res.summary["observables"]
            s = obs[_stress_key(model)]
            # the plate force, or the virial stress of a periodic cell (F = sigma_xy H^2)
            to_force = shear_protocol(model).to_force(model)
            p.force, p.force_sem = s["mean"] * to_force, s["sem"] * to_force
            p.tau, p.tau_sem = p.force / H**2, p.force_sem / H**2
            p.n_samples = int(s["n_samples"])
            zv_key = _zv_key(model)
            if zv_key in obs:
                zv, zv_sem = obs[zv_key]["mean"] * to_force, obs[zv_key]["sem"] * to_force
                p.force_zv, p.force_zv_sem = zv, zv_sem
                p.tau_zv, p.tau_zv_sem = zv / H**2, zv_sem / H**2
            p.acceptance = float(res.summary.get("acceptance", float("nan")))
            if p.acceptance < LOW_ACCEPTANCE:
                warnings.append(
                    f"gamma = {p.gamma:g}: acceptance {p.acceptance:.3f} at dt = {dt:.3g}: the "
                    "members hardly leave their starting draws, so the thermal columns are "
                    "mostly those of the start; lower integrator.dt (femld validate "
                    "recommends one) and raise the step count"
                )
            p.afn, p.afn_sem = _nonaffinity_with_error(model, mean.members)
            thermal_done.append(i)
            if on_level is not None:
                on_level(snapshot(False))
    return snapshot(True)


#: the columns a thermal level fills (taken over from an interrupted sweep's table)
THERMAL_FIELDS = (
    "tau", "tau_sem", "afn", "afn_sem", "tau_zv", "tau_zv_sem", "acceptance", "force", "force_sem",
    "force_zv", "force_zv_sem", "n_samples", "wall_s", "dt", "start",
)  # fmt: skip


def _check_resumable(done: ShearTable, strains: list[float]) -> None:
    gammas = [p.gamma for p in done.points]
    if gammas != strains:
        raise ModelError(
            f"the partial sweep to resume has strains {gammas}, this one {strains}; resume with "
            "the same --strains, or start a new sweep in another --out"
        )


def _table(scene, points, G0, H, warnings, use_zv, athermal_wall, thermal, complete,
           thermal_done) -> ShearTable:  # fmt: skip
    """The sweep's table, finished (``complete``) or so far."""
    starts = sorted({p.start for p in points if p.start is not None})
    meta = {
        # what the thermal runs started from (their summaries' "start"); None without any
        "start": starts[0] if len(starts) == 1 else (starts or None),
        "estimator": "zero-variance" if use_zv else "plain",
        "warnings": list(warnings),
        "athermal_wall_s": athermal_wall,
        "thermal_wall_s": float(sum(p.wall_s for p in points)),
        "complete": bool(complete),
        "thermal_done": list(thermal_done) if thermal else [],
    }
    if thermal:
        meta.update(
            integrator=scene.integrator.model_dump(),
            run=scene.run.model_dump(),
            bath=scene.model.bath.model_dump(),
        )
    return ShearTable(points=[replace(p) for p in points], G0=G0, H=H, meta=meta)


def differential_modulus(table: ShearTable) -> tuple[np.ndarray, np.ndarray]:
    """Athermal differential modulus ``K' = d tau / d gamma`` between consecutive levels.

    Returns ``(tau_mid / G0, K' / G0)`` at the midpoints of the level pairs.
    """
    g = table.column("gamma")
    ath = table.column("tau_athermal")
    Kp = np.diff(ath) / np.diff(g)
    return 0.5 * (ath[1:] + ath[:-1]) / table.G0, Kp / table.G0


def regime_transitions(
    table: ShearTable, entropic: float = 0.1, hardening: float = 0.1
) -> dict[str, float]:
    """Stress levels ``tau/G0`` where the response changes character (Fig. 7).

    * ``I_II`` (entropy -> bending): the athermal ``tau/G0`` of the first level after the last
      one at which the thermal stress differs from the athermal one by more than
      ``entropic`` (relative);
    * ``II_III`` (bending -> stretching): the onset of strain stiffening, the athermal
      ``tau/G0`` at the end of the softest interval of the differential modulus
      ``K' = d tau/d gamma``, provided ``K'`` rises afterwards by more than ``hardening``
      (relative) above that minimum.  For a network that only stiffens this is the first level
      where ``K'`` exceeds ``(1 + hardening) G0``; a network that first softens (buckling of
      compressed filaments) stiffens from the bottom of its softening.

    The thermal stress is :meth:`ShearTable.best`: the zero-variance estimate where the table
    has one, the plain average elsewhere.  NaN marks a transition outside the strain range (or
    a table without the needed columns).
    """
    g = table.column("gamma")
    ath = table.column("tau_athermal")
    th, _ = table.best()
    out = {"I_II": float("nan"), "II_III": float("nan")}
    dev = np.abs(th - ath) / np.abs(ath)
    if len(g) and np.all(np.isfinite(dev)):
        bad = np.flatnonzero(dev > entropic)
        k = 0 if len(bad) == 0 else bad[-1] + 1
        if k < len(g):
            out["I_II"] = float(ath[k] / table.G0)
    if len(g) >= 2 and np.all(np.isfinite(ath)):
        _, Kp = differential_modulus(table)
        Kp = np.concatenate([[1.0], Kp])  # K'/G0 = 1 at the linear start
        k = int(np.argmin(Kp))
        later = np.flatnonzero(Kp[k + 1 :] > (1.0 + hardening) * max(Kp[k], 0.0))
        if len(later):
            onset = k if k > 0 else k + later[0]
            out["II_III"] = float(ath[onset] / table.G0)
    return out
