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
]


def sheared(spec: ModelSpec, gamma: float, **shear: Any) -> ModelSpec:
    """``spec`` with the simple-shear protocol at strain ``gamma`` (other keys kept)."""
    base = spec.shear.model_dump() if spec.shear is not None else {}
    base.update(shear)
    base["gamma"] = float(gamma)
    return spec.model_copy(update={"shear": SimpleShear(**base)})


def _model(obj, gamma: float | None = None) -> Model:
    if isinstance(obj, Model):
        if gamma is not None and obj.shear is not None and obj.shear.gamma != gamma:
            return Model.from_spec(sheared(obj.spec, gamma))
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


def athermal_response(network, strains: Sequence[float], tol: float = 1e-9):
    """Static equilibria along a strain path (continuation from one level to the next).

    Returns a list of ``(gamma, F, Afn, q)``.  Each level's Newton iteration starts from the
    previous equilibrium plus the affine increment of the strain, which keeps large strains
    within Newton's basin.
    """
    from ..static import solve_static

    spec = network.model if isinstance(network, Scene) else network
    if isinstance(spec, Model):
        spec = spec.spec
    out = []
    prev_x = None
    prev_g = 0.0
    for g in strains:
        model = _model(spec, float(g))
        if prev_x is None:
            q0 = model.initial_q()
        else:
            x_guess = prev_x + model.affine_displacement(float(g) - prev_g)
            q0 = np.asarray(model.P.T @ (x_guess - model.x0))
        res = solve_static(model, q0=q0, tol=tol, max_iter=80)
        x = model.full(res.q[None, :])
        F = float(plate_force(model, x)[0])
        afn = float(nonaffinity(model, x)[0])
        out.append((float(g), F, afn, res.q))
        prev_x, prev_g = x[0], float(g)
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

    Returns
    -------
    ShearTable
    """
    from ..api import build_integrator
    from ..simulation import Simulation

    if thermal:
        missing = [k for k in ("integrator", "run") if getattr(scene, k) is None]
        if scene.model.bath is None:
            missing.append("model.bath")
        if missing:
            raise ModelError(
                f"a thermal strain sweep needs {', '.join(missing)} in the scene; add them or "
                "ask for the athermal response only"
            )
    strains = [float(g) for g in strains]
    G0 = linear_modulus(scene.model)
    points = [ShearPoint(gamma=g) for g in strains]
    H = _model(scene.model, 0.0).shear.height
    if athermal:
        t0 = time.perf_counter()
        for p, (_, F, afn, _) in zip(points, athermal_response(scene.model, strains), strict=True):
            p.tau_athermal = F / H**2
            p.afn_athermal = afn
        athermal_wall = time.perf_counter() - t0
    else:
        athermal_wall = 0.0
    if thermal:
        run = scene.run
        for i, p in enumerate(points):
            t0 = time.perf_counter()
            model = _model(scene.model, p.gamma)
            integ = build_integrator(model, scene.integrator)
            level_run = run.model_copy(update={"seed": run.seed + i})
            mean = _MeanDisplacement(run.sample_every, run.burn_in)
            sim = Simulation(
                model, integ, level_run, ["shear_force"], progress=progress, reporters=[mean]
            )
            res = sim.run()
            s = res.summary["observables"]["shear_force"]
            p.force, p.force_sem = s["mean"], s["sem"]
            p.tau, p.tau_sem = p.force / H**2, p.force_sem / H**2
            p.n_samples = int(s["n_samples"])
            p.afn = float(nonaffinity(model, mean.mean[None, :])[0])
            p.wall_s = time.perf_counter() - t0
    meta = {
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


def regime_transitions(
    table: ShearTable, entropic: float = 0.1, hardening: float = 0.1
) -> dict[str, float]:
    """Stress levels ``tau/G0`` where the response changes character (Fig. 7).

    * regime I -> II (entropy -> bending): the largest athermal ``tau/G0`` up to which the
      thermal stress differs from the athermal one by more than ``entropic`` (relative);
      the transition is placed at the first level after it where they agree;
    * regime II -> III (bending -> stretching): the first level where the athermal stress
      exceeds the linear response ``G0 gamma`` by more than ``hardening`` (relative).

    Returns ``{"I_II": tau/G0, "II_III": tau/G0}`` (NaN when a transition is not in range),
    read off the athermal stress of the first level past each threshold.
    """
    g = table.column("gamma")
    ath = table.column("tau_athermal")
    th = table.column("tau")
    out = {"I_II": float("nan"), "II_III": float("nan")}
    dev = np.abs(th - ath) / np.abs(ath)
    bad = np.flatnonzero(dev > entropic)
    if np.all(np.isfinite(dev)):
        k = 0 if len(bad) == 0 else bad[-1] + 1
        if k < len(g):
            out["I_II"] = float(ath[k] / table.G0)
    hard = ath / (table.G0 * g) - 1.0
    over = np.flatnonzero(hard > hardening)
    if len(over):
        out["II_III"] = float(ath[over[0]] / table.G0)
    return out
