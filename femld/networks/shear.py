r"""Simple shear of filament networks: linear modulus, strain sweeps, regime transitions.

The protocol (scene key ``model.shear``, :class:`femld.scene.SimpleShear`): nodes on the
bottom edge clamped, nodes on the top edge attached to a rigid plate displaced by
``Delta = gamma H`` along x, lateral sides free.  Each strain level starts from the affinely
sheared network, as in the source paper.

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
and returns a :class:`ShearTable` (``gamma, tau, tau_sem, afn, tau_athermal, afn_athermal``).
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import scipy.sparse.linalg as spla

from ..model import Model, ModelError
from ..observables import nonaffinity, plate_force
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
]


def sheared(spec: ModelSpec, gamma: float, **shear: Any) -> ModelSpec:
    """``spec`` with the simple-shear protocol at strain ``gamma`` (other keys kept)."""
    base = spec.shear.model_dump() if spec.shear is not None else {}
    base.update(shear)
    base["gamma"] = float(gamma)
    return spec.model_copy(update={"shear": SimpleShear(**base)})


def _model(obj, gamma: float | None = None) -> Model:
    if isinstance(obj, Model):
        if obj.shear is None or (gamma is not None and obj.shear.gamma != gamma):
            return Model.from_spec(sheared(obj.spec, 0.0 if gamma is None else gamma))
        return obj
    spec = obj.model if isinstance(obj, Scene) else obj
    if gamma is not None or spec.shear is None:
        spec = sheared(spec, 0.0 if gamma is None else gamma)
    return Model.from_spec(spec)


def linear_modulus(network) -> float:
    """Zero-temperature linear shear modulus ``G0 = F / (gamma H^2)``.

    Parameters
    ----------
    network : ModelSpec, Scene or Model
        A network scene; the shear protocol is added when it has none.

    Returns
    -------
    float
        ``G0`` in the units of ``tau`` (force / length^2).  The reference tangent is the
        linear stiffness (the reference state is stress-free), so this is the exact limit
        ``lim_{gamma -> 0} tau / gamma`` of the athermal response.
    """
    model = _model(network, 1.0)  # unit strain: x0 carries Delta = H on the plate
    K = model.K.tocsc()
    rhs = -np.asarray(model.P.T @ (model.K_full @ model.x0))
    q = spla.splu(K).solve(rhs)
    x = model.P @ q + model.x0
    g = model.K_full @ x
    F = float(g[model.shear.top * model.node_dofs].sum())
    return F / model.shear.height**2


def athermal_response(network, strains: Sequence[float], tol: float = 1e-9, max_halvings: int = 8):
    """Static equilibria along a strain path (continuation from one level to the next).

    Returns a list of ``(gamma, F, Afn, q)``.  Each level's Newton iteration starts from the
    previous equilibrium plus the affine increment of the strain, which keeps large strains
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

    spec = network.model if isinstance(network, Scene) else network
    if isinstance(spec, Model):
        spec = spec.spec
    out = []
    prev_x = None
    prev_g = 0.0

    def solve(g, x_from, g_from):
        model = _model(spec, g)
        if x_from is None:
            q0 = model.initial_q()
        else:
            x_guess = x_from + model.affine_displacement(g - g_from)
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
        F = float(plate_force(model, x)[0])
        afn = float(nonaffinity(model, x)[0])
        out.append((g, F, afn, res.q))
    return out


class _MeanDisplacement(Reporter):
    """Accumulates the ensemble- and time-averaged full displacement after ``burn_in``."""

    def __init__(self, every: int, burn_in: float):
        super().__init__(every)
        self.burn_in = burn_in
        self.total = None
        self.count = 0

    def report(self, sim, snap) -> None:
        if snap.t + 1e-15 < self.burn_in:
            return
        m = snap.x.mean(axis=0)
        self.total = m if self.total is None else self.total + m
        self.count += 1

    @property
    def mean(self) -> np.ndarray:
        return self.total / max(self.count, 1)


def _thermal_level(scene, model, i, q0, refine, progress):
    """One thermal level at ``dt / 4**refine``; ``(None, None, dt)`` when it diverged."""
    from ..api import build_integrator
    from ..simulation import Simulation
    from ..static import ConvergenceError

    factor = 4**refine
    ispec = scene.integrator.model_copy(update={"dt": scene.integrator.dt / factor})
    run = scene.run
    level_run = run.model_copy(
        update={"seed": run.seed + i, "sample_every": run.sample_every * factor}
    )
    integ = build_integrator(model, ispec)
    mean = _MeanDisplacement(level_run.sample_every, run.burn_in)
    sim = Simulation(model, integ, level_run, ["shear_force"], progress=progress, reporters=[mean])
    try:
        res = sim.run(None if q0 is None else sim.initial_state(q0))
    except (FloatingPointError, ConvergenceError):
        # NonFiniteError is a FloatingPointError; ConvergenceError: the fast-DOF equilibrium
        # inside a step that has run away
        return None, None, ispec.dt
    bound = 10.0 * model.shear.height
    if not np.all(np.isfinite(mean.mean)) or np.abs(mean.mean).max() > bound:
        return None, None, ispec.dt
    return res, mean, ispec.dt


@dataclass
class ShearPoint:
    """One strain level of a sweep (NaN where a column was not computed)."""

    gamma: float
    tau: float = float("nan")
    tau_sem: float = float("nan")
    afn: float = float("nan")
    tau_athermal: float = float("nan")
    afn_athermal: float = float("nan")
    force: float = float("nan")
    force_sem: float = float("nan")
    n_samples: int = 0
    wall_s: float = 0.0
    dt: float = float("nan")


@dataclass
class ShearTable:
    """Result of :func:`strain_sweep`; ``G0`` from the linear response, ``H`` the height."""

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
    )

    def column(self, name: str) -> np.ndarray:
        if name == "tau_over_G0":
            return self.column("tau") / self.G0
        if name == "tau_athermal_over_G0":
            return self.column("tau_athermal") / self.G0
        return np.array([getattr(p, name) for p in self.points], float)

    def rows(self) -> list[dict[str, float]]:
        return [{c: float(self.column(c)[i]) for c in self.COLUMNS} for i in range(len(self))]

    def __len__(self) -> int:
        return len(self.points)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(self.COLUMNS), lineterminator="\n")
        w.writeheader()
        for r in self.rows():
            w.writerow({k: f"{v:.10g}" for k, v in r.items()})
        return buf.getvalue()

    def to_json(self) -> str:
        return json.dumps(
            {
                "G0": self.G0,
                "H": self.H,
                "columns": list(self.COLUMNS),
                "rows": self.rows(),
                "points": [asdict(p) for p in self.points],
                "meta": self.meta,
            },
            indent=2,
            allow_nan=True,
        )

    def format(self) -> str:
        lines = [
            f"G0 = {self.G0:.6g} (linear, zero temperature), H = {self.H:g}",
            f"{'gamma':>10} {'tau/G0':>11} {'sem/G0':>10} {'Afn':>9} {'athermal/G0':>12} "
            f"{'Afn_ath':>9}",
        ]
        for p in self.points:
            lines.append(
                f"{p.gamma:10.4g} {p.tau / self.G0:11.4g} {p.tau_sem / self.G0:10.3g} "
                f"{p.afn:9.4g} {p.tau_athermal / self.G0:12.5g} {p.afn_athermal:9.4g}"
            )
        return "\n".join(lines)


def strain_sweep(
    scene: Scene,
    strains: Sequence[float],
    *,
    thermal: bool = True,
    athermal: bool = True,
    start: str = "equilibrium",
    max_refinements: int = 2,
    progress: bool = False,
) -> ShearTable:
    """Shear stress and non-affinity over a list of strains, with and without noise.

    Parameters
    ----------
    scene : Scene
        A network scene.  Thermal levels use its ``model.bath``, ``integrator`` and ``run``
        (``run.seed`` offset by the level index so that levels are independent); the shear
        protocol is added (or its ``gamma`` replaced) level by level.
    strains : sequence of float
        Strain levels ``gamma``.
    thermal, athermal : bool
        Which columns to compute: the thermal average (time after ``run.burn_in`` and the
        ensemble; ``tau_sem`` from the spread of member averages) and the zero-temperature
        static equilibrium.
    start : {"equilibrium", "affine"}
        Initial state of every thermal level.  ``equilibrium`` (default) starts from the
        athermal static equilibrium at that strain; ``affine`` starts from the affinely
        sheared network, as the paper does.  Both reach the same stationary state; the affine
        start puts axial forces ``~ EA gamma / 2`` into the network, a transient that a step
        sized for the thermal dynamics cannot follow beyond ``gamma ~ 1e-3`` (the
        linearised step then diverges), and that ``run.burn_in`` would discard anyway.
    max_refinements : int
        A thermal level whose run goes non-finite, or whose mean displacement leaves the box
        by more than ten box heights, is run again with the time step divided by 4 (and
        ``sample_every`` multiplied by 4), up to this many times; ``ShearPoint.dt`` records
        the step that was used, and a level that diverges at every step stays NaN.

    Returns
    -------
    ShearTable
    """

    if thermal:
        missing = [k for k in ("integrator", "run") if getattr(scene, k) is None]
        if scene.model.bath is None:
            missing.append("model.bath")
        if missing:
            raise ModelError(
                f"a thermal strain sweep needs {', '.join(missing)} in the scene; add them or "
                "ask for the athermal response only"
            )
    if start not in ("equilibrium", "affine"):
        raise ModelError(f"start = {start!r}; use 'equilibrium' or 'affine'")
    strains = [float(g) for g in strains]
    unit = _model(scene.model, 1.0)  # one compile serves G0 and the height
    G0 = linear_modulus(unit)
    H = unit.shear.height
    points = [ShearPoint(gamma=g) for g in strains]
    starts: list[np.ndarray | None] = [None] * len(strains)
    athermal_wall = 0.0
    if athermal or (thermal and start == "equilibrium"):
        t0 = time.perf_counter()
        cold = scene.model.model_copy(update={"bath": None})
        for k, (p, (_, F, afn, q)) in enumerate(
            zip(points, athermal_response(cold, strains), strict=True)
        ):
            if athermal:
                p.tau_athermal = F / H**2
                p.afn_athermal = afn
            starts[k] = q
        athermal_wall = time.perf_counter() - t0
    if thermal:
        for i, p in enumerate(points):
            t0 = time.perf_counter()
            model = _model(scene.model, p.gamma)
            q0 = starts[i] if start == "equilibrium" else None
            for refine in range(max_refinements + 1):
                res, mean, dt = _thermal_level(scene, model, i, q0, refine, progress)
                if res is not None:
                    break
            p.wall_s = time.perf_counter() - t0
            p.dt = dt
            if res is None:  # diverged at every step size: the level stays NaN
                continue
            s = res.summary["observables"]["shear_force"]
            p.force, p.force_sem = s["mean"], s["sem"]
            p.tau, p.tau_sem = p.force / H**2, p.force_sem / H**2
            p.n_samples = int(s["n_samples"])
            p.afn = float(nonaffinity(model, mean.mean[None, :])[0])
    meta = {
        "start": start,
        "athermal_wall_s": athermal_wall,
        "thermal_wall_s": float(sum(p.wall_s for p in points)),
    }
    if thermal:
        meta.update(
            integrator=scene.integrator.model_dump(),
            run=scene.run.model_dump(),
            bath=scene.model.bath.model_dump(),
        )
    return ShearTable(points=points, G0=G0, H=H, meta=meta)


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

    NaN marks a transition outside the strain range (or a table without the needed columns).
    """
    g = table.column("gamma")
    ath = table.column("tau_athermal")
    th = table.column("tau")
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
