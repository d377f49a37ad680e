r"""Viscoelastic spectrum ``G*(omega) = G' + i G''`` of a network: oscillatory shear and
Green--Kubo.

**Oscillatory shear** (:func:`oscillatory_moduli`).  The strain ``gamma(t) = gamma_0 sin(omega t)``
is imposed through the Lees--Edwards offset of a periodic cell (``model.periodic``) or the plate
of a ``model.shear`` scene by an :class:`femld.protocols.OscillatoryStrain` driving a
:class:`femld.simulation.Simulation` (the strain at ``t_n + theta dt``, where the ``implicit``
step evaluates its forcing, held in the state's ``params``).  After ``transient``
cycles the conjugate stress ``s(t)`` is projected on whole cycles,

.. math::
    G' = \frac{2}{\gamma_0 M} \sum_n s_n \sin\omega t_n ,\qquad
    G'' = \frac{2}{\gamma_0 M} \sum_n s_n \cos\omega t_n ,

(``M`` samples over ``cycles`` periods; exact orthogonality for uniformly sampled whole periods).
The stress is the one conjugate to the imposed strain: ``s = (1/V) dU/dgamma`` at fixed
non-affine displacement in a periodic cell (it equals the virial ``stress_xy`` at a static
equilibrium), the paper's ``tau = F / H^2`` for the plate.  Standard errors come from the
spread of the ensemble members' estimates (independent); zero at zero temperature, where the
drag alone gives ``G''``.  The steady-state error of the ``implicit`` step is ``O((omega
dt)^2)`` at ``theta = 1/2`` and ``O(omega dt)`` at ``theta = 1``; ``steps_per_cycle`` (default
200) sets ``dt_omega = 2 pi / (omega steps_per_cycle)`` where the scene's ``dt`` allows.

**Green--Kubo** (:func:`green_kubo_moduli`, periodic cells).  In the fixed-strain ensemble the
linear response to ``gamma(t)`` follows from equilibrium fluctuations at ``gamma = 0``
(fluctuation--dissipation),

.. math::
    G^*(\omega) = G_\infty - \frac{V}{kT} C(0) + i\omega \frac{V}{kT}
                  \int_0^\infty C(t) e^{-i\omega t} dt ,

with ``C(t) = <ds(0) ds(t)>`` the autocorrelation of the conjugate stress and ``G_infty =
<b^T K_t b> / V`` the Born (affine, instantaneous) term.  The integral is the trapezoidal rule on
the sampled correlation up to ``t_max``; the standard error is the spread of the members'
estimates.  The formula needs the correlation of the Langevin dynamics: the points are marked
unresolved (``info["green_kubo"]["resolved"]``, with a warning) where the run is short against
``tau_1``, where a Metropolis chain rejects (acceptance below :data:`GK_MIN_ACCEPTANCE`) or
where a theta > 1/2 step damps the stiffest mode's variance (:data:`GK_MAX_DAMPING`).  Where the
dynamics are resolved both methods agree within their error bars (``tests/test_rheology.py``).
"""

from __future__ import annotations

import copy
import csv
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import registry
from ..api import build_integrator, build_simulation
from ..assembly import _block_diag
from ..errors import ConvergenceError, ModelError
from ..integrators.base import State
from ..linalg import sparse_solve
from ..model import Model
from ..observables import BoundObservable, Observable
from ..protocols import OscillatoryStrain
from ..reporters.base import Reporter
from ..scene import IntegratorSpec, RunSpec, Scene
from ..simulation import NonFiniteError, StepFailedError
from ..start import default_start, initial_states
from .periodic import strain_direction

__all__ = [
    "ModuliTable",
    "conjugate_stress",
    "stress_observable",
    "STRESS_KEY",
    "oscillatory_moduli",
    "green_kubo_moduli",
    "parse_omegas",
    "COLUMNS",
]

#: a frequency is run with at least this many steps per cycle (finer than the scene's dt if need
#: be): fewer leave the moduli meaningless
MIN_STEPS_PER_CYCLE = 16
#: Green-Kubo needs a run of this many slowest relaxation times (its stress variance term is
#: taken about the run's own mean, which absorbs the slow modes of a shorter run) and a
#: correlation window of at least GK_WINDOW_TAU of them; points outside are marked unresolved
GK_RUN_TAU = 4.0
GK_WINDOW_TAU = 1.0
#: Green-Kubo reads the physical dynamics' time correlation off the run.  A Metropolis chain has
#: it only where (almost) every step is accepted: a rejection stalls the chain, which stretches
#: the correlation and stiffens the moduli (the README's thermal Mikado cell at acceptance 0.11
#: gave G'(1e4) = 5.2e5 +/- 0.4e5 against 7.2e4 +/- 1.1e4 by oscillatory shear)
GK_MIN_ACCEPTANCE = 0.9
#: the theta-method's stationary variance of a mode of rate lambda is ``1 / (1 + (theta - 1/2)
#: lambda dt)`` of the exact one (the OU recursion): the stress variance term needs it within
#: this fraction on the stiffest mode (implicit theta = 1 on the same cell gave a variance term
#: of 2.6e5 against the exact sampler's 6.2e5)
GK_MAX_DAMPING = 0.01

COLUMNS = ("omega", "G_storage", "G_loss", "G_storage_sem", "G_loss_sem", "method")


@dataclass
class ModuliTable:
    """One row per (frequency, method): ``omega`` [rad / time], moduli and their standard
    errors [stress], ``method`` (``oscillatory`` or ``green-kubo``); ``info`` holds the run
    settings and warnings written to ``moduli.json``."""

    omega: list[float] = field(default_factory=list)
    G_storage: list[float] = field(default_factory=list)
    G_loss: list[float] = field(default_factory=list)
    G_storage_sem: list[float] = field(default_factory=list)
    G_loss_sem: list[float] = field(default_factory=list)
    method: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def add(self, omega, Gp, Gpp, Gp_sem, Gpp_sem, method) -> None:
        self.omega.append(float(omega))
        self.G_storage.append(float(Gp))
        self.G_loss.append(float(Gpp))
        self.G_storage_sem.append(float(Gp_sem))
        self.G_loss_sem.append(float(Gpp_sem))
        self.method.append(str(method))

    def extend(self, other: ModuliTable) -> ModuliTable:
        for k in COLUMNS:
            getattr(self, k).extend(getattr(other, k))
        warns = self.info.get("warnings", []) + other.info.get("warnings", [])
        self.info.update(other.info)
        if warns:
            self.info["warnings"] = warns
        return self

    @classmethod
    def from_json(cls, text: str) -> ModuliTable:
        """The table of a ``moduli.json`` (as :meth:`write` wrote it)."""
        d = json.loads(text)
        table = cls(info={k: v for k, v in d.items() if k not in ("columns", "rows")})
        for r in d["rows"]:
            table.add(*(r[c] for c in COLUMNS))
        return table

    def rows(self, method: str | None = None) -> list[dict]:
        out = [
            dict(zip(COLUMNS, r, strict=True))
            for r in zip(*(getattr(self, k) for k in COLUMNS), strict=True)
        ]
        return [r for r in out if method is None or r["method"] == method]

    def write(self, out: str | Path, title: str = "") -> dict[str, Path]:
        """Write ``moduli.csv``, ``moduli.json`` and ``moduli.png`` into directory ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"csv": out / "moduli.csv", "json": out / "moduli.json", "png": out / "moduli.png"}
        # each through a temporary file renamed over it: an interrupt never leaves half a table
        tmp = {k: v.with_name(f"{v.stem}.tmp{v.suffix}") for k, v in paths.items()}
        with open(tmp["csv"], "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(COLUMNS)
            for r in self.rows():
                w.writerow([f"{r[k]:.10g}" if k != "method" else r[k] for k in COLUMNS])
        tmp["json"].write_text(
            json.dumps({"columns": list(COLUMNS), "rows": self.rows(), **self.info}, indent=2)
            + "\n"
        )
        self.plot(tmp["png"], title)
        for k in ("csv", "png", "json"):  # the json last: it is what --resume reads
            tmp[k].replace(paths[k])
        return paths

    def plot(self, path: str | Path, title: str = "") -> Path:
        """Log-log G', G'' against omega, with the error bars the table has and what they are
        in the title; the exact zero-temperature spectrum (where ``info`` has it) under the
        points (Green-Kubo drawn 7 % right of oscillatory where both are there).  A symmetric-log
        axis where any value is <= 0 (a noisy thermal point), so that
        no point is dropped."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        exact = self.info.get("exact_zero_temperature")
        styles = {"oscillatory": ("o", "-"), "green-kubo": ("s", "--")}
        # with both methods at the same frequencies, Green-Kubo is drawn 7 % to the right so
        # that neither hides the other (the table keeps the true omega)
        shift = {"green-kubo": 1.07} if len(set(self.method)) > 1 else {}
        values = np.array(self.G_storage + self.G_loss, float)
        gk = self.info.get("green_kubo", {})
        unresolved = ", unresolved: see the warnings" if gk.get("resolved") is False else ""
        for meth in dict.fromkeys(self.method):
            rows = self.rows(meth)
            w = np.array([r["omega"] for r in rows])
            mk, ls = styles.get(meth, ("^", ":"))
            for key, sem, col, name in (
                ("G_storage", "G_storage_sem", "C0", "G'"),
                ("G_loss", "G_loss_sem", "C3", "G''"),
            ):
                y = np.array([r[key] for r in rows])
                e = np.array([r[sem] for r in rows])
                ax.errorbar(
                    w * shift.get(meth, 1.0),
                    y,
                    yerr=e if np.any(e > 0) else None,
                    marker=mk,
                    ls="none" if exact else ls,  # the exact curve is the line to read
                    color=col,
                    capsize=3,
                    mfc="white" if meth == "green-kubo" else col,
                    label=f"{name} ({meth}{unresolved if meth == 'green-kubo' else ''})",
                )
        if exact:
            for key, ls, name in (("G_storage", "-", "G'"), ("G_loss", "--", "G''")):
                ax.plot(
                    exact["omega"],
                    exact[key],
                    color="k",
                    lw=0.9,
                    ls=ls,
                    zorder=1,  # under the points, which carry no line of their own here
                    label=f"{name} exact (T = 0, linear spectrum)",
                )
                values = np.append(values, exact[key])
        ax.set_xscale("log")
        notes = []
        if len(values) and np.all(values > 0):
            ax.set_yscale("log")
        elif len(values):
            big = float(np.abs(values).max()) or 1.0
            small = np.abs(values[values != 0])
            lin = max(float(small.min()) if len(small) else big, 1e-3 * big)
            ax.set_yscale("symlog", linthresh=lin)
            notes.append(f"symmetric-log axis (linear within +/-{lin:.2g}): some values <= 0")
        if shift:
            notes.append("green-kubo drawn 7 % right")
        sems = np.array(self.G_storage_sem + self.G_loss_sem, float)
        B = self.info.get("ensemble", self.info.get("green_kubo", {}).get("ensemble"))
        if not np.any(sems > 0):
            notes.append("no error bars: SE = 0 (zero temperature, deterministic)")
        elif B == 1:
            notes.append("error bars: 1 SE over the measured cycles (one member)")
        else:
            notes.append(f"error bars: 1 SE over {B} independent members")
        ax.set_xlabel(r"$\omega$ [rad / time unit]")
        ax.set_ylabel(f"G', G'' [{self.info.get('stress_unit', 'stress')}]")
        ax.set_title("\n".join([title or "viscoelastic moduli", "; ".join(notes)]), fontsize=8)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(path, dpi=130)
        plt.close(fig)
        return Path(path)


def parse_omegas(text: str) -> np.ndarray:
    """``lo:hi:n`` (n log-spaced values) or a comma list; refuses non-positive values."""
    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            lo, hi, n = float(lo), float(hi), int(n)
            if n < 1 or not (0 < lo <= hi) or not math.isfinite(hi):
                raise ValueError
            w = np.geomspace(lo, hi, n)
        else:
            w = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(
            f"--omega {text!r}: give lo:hi:n (n log-spaced angular frequencies, 0 < lo <= hi) "
            "or a comma-separated list of positive values, e.g. 1e2:1e6:9"
        ) from None
    if not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError(f"--omega {text!r}: every angular frequency must be positive and finite")
    return w


# -- the stress conjugate to the imposed strain ----------------------------------------------------
#: observable key of the conjugate stress in a rheology run's samples
STRESS_KEY = "conjugate_stress"


def stress_observable(model: Model) -> tuple[BoundObservable, float, str]:
    """The stress conjugate to the imposed strain as a bound observable (key
    :data:`STRESS_KEY`, values (B,)), its volume ``V`` and unit label.

    Periodic cell: ``s = (1/V) dU/dgamma`` at fixed non-affine displacement, ``V`` the cell
    area or volume.  Plate (``model.shear``): ``tau = F / H^2`` (the paper's convention),
    ``dU/dgamma = F H``, so ``V = H^3``.  It is evaluated on the model the run hands it, the
    model under the state's strain (:meth:`femld.simulation.Simulation.model_at`).
    """
    if model.periodic is not None:
        b = strain_direction(model)  # independent of gamma
        V = model.periodic.volume

        def fn(m, x, _fi):
            fe = m.elements.internal_force(m.element_dofs(x))
            return fe.reshape(len(x), -1) @ b / V

        unit = "energy / area" if model.dimension == 2 else "energy / volume"
    elif model.shear is not None:
        from ..observables import plate_force

        H = model.shear.height

        def fn(m, x, _fi):
            return plate_force(m, x) / H**2

        V, unit = H**3, "force / length^2 (tau = F / H^2)"
    else:
        raise ModelError(
            "rheology needs an imposed strain: give model.periodic: {box: [...]} (Lees-Edwards) "
            "or model.shear: {gamma: 0} (the plate)"
        )
    obs = Observable(name=STRESS_KEY, fn=fn, doc="stress conjugate to the imposed strain")
    return BoundObservable(key=STRESS_KEY, obs=obs, filament_index=None), V, unit


def conjugate_stress(model: Model) -> tuple[Callable[[np.ndarray], np.ndarray], float, str]:
    """``s(q)`` (B,) of :func:`stress_observable` at the model's own strain, ``V`` and unit."""
    obs, V, unit = stress_observable(model)
    return (lambda q: obs(model, model.full(q))), V, unit


def _integrator_spec(scene: Scene, for_what: str) -> IntegratorSpec:
    spec = scene.integrator
    if spec is None:
        raise ModelError(
            f"{for_what} needs an integrator section with the time step, e.g. `integrator: "
            "{type: implicit, dt: 1.0e-5, theta: 0.5}`"
        )
    return spec


def _check_model(model: Model) -> None:
    if model.linear:
        raise ModelError(
            "rheology needs an extensible network (material.EA): the linear path has no "
            "imposed strain"
        )


#: the integrator a driven run uses where the scene names none that can follow a driven strain:
#: ``implicit`` at theta = 1 with a bath (theta = 1/2 failed its Newton iteration on the thermal
#: 120 nm Mikado cell at omega = 1e2, step 31 at 200 steps per cycle and step 44 at 800, and at
#: omega = 1e4, step 279; theta = 1 ran there, with a steady-response error O(omega dt) =
#: O(2 pi / N)), theta = 1/2 without one (second order, no noise to excite the stiff modes)
DRIVEN_THETA = {"thermal": 1.0, "athermal": 0.5}


def _drive_spec(
    scene: Scene,
    omegas: np.ndarray,
    steps_per_cycle: int,
    warns: list[str],
    *,
    integrator: str | None = None,
    theta: float | None = None,
    strict: bool = False,
) -> IntegratorSpec:
    """The integrator of a driven run: ``integrator`` (a name, refused where it cannot follow a
    driven strain) or the scene's where it can, otherwise ``implicit`` at
    :data:`DRIVEN_THETA` (with a warning; ``strict`` refuses instead); ``theta`` overrides the
    scheme's theta.  The step is the scene's, or ``2 pi / (max(omega) steps_per_cycle)``."""
    spec = scene.integrator
    dt = spec.dt if spec is not None else 2 * math.pi / (float(omegas.max()) * steps_per_cycle)
    default_theta = DRIVEN_THETA["thermal" if scene.model.bath is not None else "athermal"]
    if integrator is not None:
        if not registry.integrators.get(integrator).driven_strain:
            raise ModelError(
                f"--integrator {integrator}: oscillatory shear needs an integrator that can "
                "follow a time-dependent strain (implicit); metropolis samples equilibrium only "
                "(a driven run has no stationary distribution for its test)"
            )
        name = integrator
        opts = spec.options if spec is not None and spec.type == integrator else {}
        if name == "implicit" and "theta" not in opts:
            opts = {**opts, "theta": default_theta}
    elif spec is not None and registry.integrators.get(spec.type).driven_strain:
        name, opts = spec.type, spec.options
    else:
        if spec is not None:
            if strict:
                raise ModelError(
                    "oscillatory shear runs an integrator that can follow a time-dependent "
                    f"strain, e.g. implicit (the scene has {spec.type!r}); give --integrator "
                    "implicit"
                )
            warns.append(
                f"oscillatory shear runs implicit theta = {_frac(default_theta)} at the scene's "
                f"dt = {spec.dt:g}: the scene's {spec.type!r} is for equilibrium sampling (a "
                "driven run has no stationary distribution for a Metropolis test, an explicit "
                "step would need dt below the stiff modes)"
            )
        name, opts = "implicit", {"theta": default_theta}
    if theta is not None:
        opts = {**opts, "theta": float(theta)}
    return IntegratorSpec(type=name, dt=dt, **opts)


def _frac(theta: float) -> str:
    return {0.5: "1/2", 1.0: "1"}.get(float(theta), f"{theta:g}")


def _retries(spec: IntegratorSpec) -> list[tuple[dict, int, str]]:
    """What a frequency whose run failed is retried with, in order: ``(options, refinement of
    the step, what changed)``.  Per-member tangents (a shared tangent is a linearisation about
    the ensemble mean), then theta = 1 (L-stable: the stiff modes are damped, where theta =
    1/2 only keeps them bounded), then the step halved and quartered (Newton starts closer to
    the solution).  The first entry is the run as asked."""
    opts = spec.options
    out = [({}, 1, "")]
    if spec.type != "implicit":
        return out + [({}, 2, "the step halved"), ({}, 4, "the step quartered")]
    cur: dict = {}
    if opts.get("tangent", "per-member") != "per-member":
        cur = {"tangent": "per-member"}
        out.append((dict(cur), 1, "per-member tangents"))
    if float(opts.get("theta", 0.5)) < 1.0:
        cur = {**cur, "theta": 1.0}
        out.append((dict(cur), 1, "theta = 1"))
    return out + [(dict(cur), 2, "the step halved"), (dict(cur), 4, "the step quartered")]


def oscillatory_moduli(
    scene: Scene,
    omegas: Sequence[float],
    amplitude: float = 1e-3,
    *,
    cycles: int = 4,
    transient: int = 2,
    steps_per_cycle: int = 200,
    progress: Callable[[str], None] | None = None,
    strict_integrator: bool = False,
    integrator: str | None = None,
    theta: float | None = None,
    retry: bool = True,
    subtraction: bool = False,
    burn_in: float = 0.0,
    burn_in_steps: int = 200,
    start: np.ndarray | None = None,
    done: ModuliTable | None = None,
    on_point: Callable[[ModuliTable], None] | None = None,
    reporters: Callable[[int, float, int], Sequence[Reporter]] | None = None,
) -> ModuliTable:
    """G', G'' from imposed ``gamma_0 sin(omega t)`` (see the module docstring).

    Each frequency is one :class:`~femld.simulation.Simulation` driven by an
    :class:`~femld.protocols.OscillatoryStrain` (two with ``subtraction``), so it has the
    bounds, interrupts, thread policy and checkpoints of every run; ``reporters(k, omega,
    drive)`` gives the reporters of frequency ``k`` (``drive`` 0, or 1 for the subtraction's
    ``-gamma_0`` run), e.g. a :class:`~femld.recording.checkpoint.CheckpointReporter`.

    ``on_point`` is called with the table so far (``info["complete"]`` False) after every
    frequency: the command line writes it, so an interrupt keeps the finished frequencies.
    ``done`` is such a partial table: its frequencies are kept as they are and the others run
    (frequency ``k`` draws from seed ``run.seed + k`` and starts from the same start states, so
    a resumed table equals the uninterrupted one bitwise).  ``info["points"]`` records, per
    frequency, the steps per cycle, the step, the integrator options and the members actually
    used, and the retries.

    ``subtraction=True`` runs every member twice from the same state with the same noise,
    driven by ``+gamma_0`` and ``-gamma_0``, and projects ``(s_+ - s_-) / 2`` (the subtraction
    technique of Ciccotti, Jacucci & McDonald 1979).  Its mean is the same linear response
    (even orders of the drive cancel exactly), but the thermal stress, identical in both
    runs to first order, cancels too: the error bar shrinks from the fluctuation--dissipation
    floor ``S_s(omega) = 2 kT G''(omega) / (V omega)`` to the spread of the members' own
    responses, at twice the cost per member.  ``burn_in`` (time) first runs ``implicit``
    theta = 1 at ``dt = burn_in / burn_in_steps`` at the starting strain, for modes slower
    than the start draw covers (a prestressed or buckled start); the fast modes it leaves
    off equilibrium relax within the ``transient`` cycles.  ``start`` (B, n_red) replaces the
    scene's start draw (states prepared elsewhere, e.g. a previous run's final states).

    The run uses ``integrator`` (by name), or the scene's integrator where it can follow a
    driven strain (:attr:`~femld.integrators.base.Integrator.driven_strain`: ``implicit``),
    or, where the scene gives another one (``metropolis`` samples equilibrium only; a driven
    protocol has no stationary distribution for its test), ``implicit`` at
    :data:`DRIVEN_THETA` (theta = 1 with a bath, 1/2 without) at the scene's ``dt`` with a
    warning (``strict_integrator=True`` refuses instead); without an integrator section, the
    same at ``dt = 2 pi / (max(omega) steps_per_cycle)``.  ``theta`` overrides the theta.
    That ``dt`` is the finest step used: each frequency runs ``N = min(steps_per_cycle,
    floor(2 pi / (omega dt)))`` steps per cycle of ``dt_omega = 2 pi / (omega N)`` (implicit
    steps are stable at any size; the steady response error is set by ``omega dt_omega = 2 pi
    / N``).  ``omega > pi / dt`` (beyond the Nyquist limit of ``dt``) is refused; a frequency
    the scene's ``dt`` resolves in fewer than :data:`MIN_STEPS_PER_CYCLE` steps runs with that
    many at a finer step, with a warning.  A frequency whose run fails (Newton not converged,
    non-finite, out of bounds) is retried as :func:`_retries` lists, from the same start and
    random stream, with a warning and the retries in its ``points`` entry (``retry=False``
    raises at the first failure).  ``scene.run`` gives the ensemble size and seed (default 1
    member, seed 0).
    """
    warns = list(done.info.get("warnings", [])) if done is not None else []
    omegas = np.asarray(omegas, float)
    spec = _drive_spec(
        scene,
        omegas,
        steps_per_cycle,
        warns,
        integrator=integrator,
        theta=theta,
        strict=strict_integrator,
    )
    if not (amplitude > 0 and math.isfinite(amplitude)):
        raise ModelError(f"--amplitude {amplitude}: give a positive strain amplitude, e.g. 1e-3")
    if cycles < 1 or transient < 0 or steps_per_cycle < 8:
        raise ModelError("cycles >= 1, transient >= 0 and steps_per_cycle >= 8 are needed")
    if not (burn_in >= 0 and math.isfinite(burn_in)) or burn_in_steps < 1:
        raise ModelError(f"--burn-in {burn_in}: give a time >= 0 (and burn_in_steps >= 1)")
    nyq = math.pi / spec.dt
    if np.any(omegas > nyq):
        raise ModelError(
            f"omega = {omegas.max():.4g} lies beyond the Nyquist limit pi / dt = {nyq:.4g} of "
            f"integrator.dt = {spec.dt:g}: a step cannot resolve that oscillation; lower the "
            "largest --omega or the time step"
        )
    run = scene.run
    B = 1 if run is None else int(run.ensemble)
    seed = 0 if run is None else int(run.seed)
    model = scene.compile()  # immutable: the strain of each step lives in the run's state
    _check_model(model)
    build_integrator(model, spec, scene.solver)  # its options are checked before any work
    stress, V, unit = stress_observable(model)
    kept = _done_points(done, omegas)
    table = ModuliTable()
    points: list[dict] = []

    def info(complete: bool) -> dict:
        return {
            "amplitude": amplitude,
            "cycles": cycles,
            "transient": transient,
            "steps_per_cycle": steps_per_cycle,
            "min_steps_per_cycle": MIN_STEPS_PER_CYCLE,
            "ensemble": B,
            "integrator": {"type": spec.type, **spec.options},
            "subtraction": bool(subtraction),
            "burn_in": burn_in,
            "stress_unit": unit,
            "warnings": list(dict.fromkeys(warns)),
            "points": list(points),
            "complete": complete,
        }

    q_start = None
    if start is not None:
        q_start = np.array(start, float)
        if q_start.shape != (B, model.n_red):
            raise ModelError(
                f"start has shape {q_start.shape}; give (run.ensemble, n_red) = ({B}, "
                f"{model.n_red}) states"
            )
    elif run is not None and model.bath is not None and len(kept) < len(omegas):
        q_start = initial_states(model, run.model_copy(update={"ensemble": B}))
    drive = _Drive(
        scene, model, stress, amplitude, cycles, transient, subtraction, B, seed, reporters,
        "given state" if start is not None else None,
    )  # fmt: skip
    for k, w in enumerate(omegas):
        if k in kept:  # finished before the interrupt: kept as written
            row, point = kept[k]
            table.add(*(row[c] for c in COLUMNS))
            points.append(point)
            continue
        # steps_per_cycle steps per period, but no step finer than the scene's dt unless that
        # leaves fewer than MIN_STEPS_PER_CYCLE: such a point is run with the finer step (an
        # implicit step is stable at any size; a cycle of 3 steps gave G' = -7360 +/- 34800)
        N = min(int(steps_per_cycle), math.floor(2 * math.pi / (w * spec.dt)))
        if N < MIN_STEPS_PER_CYCLE:
            warns.append(
                f"omega = {w:.4g}: the scene's dt = {spec.dt:g} gives {N} steps per cycle; run "
                f"with {MIN_STEPS_PER_CYCLE} (dt = {2 * math.pi / (w * MIN_STEPS_PER_CYCLE):.3g})"
            )
            N = MIN_STEPS_PER_CYCLE
        st = State.initial(model, B, seed + k, q0=q_start)
        if burn_in > 0:
            st = _burn_in(scene, model, spec, st, burn_in, burn_in_steps, w)
        s, tt, used, Nk, retries = drive.with_retries(k, w, spec, N, st, retry)
        if retries:
            warns.append(
                f"omega = {w:.4g}: the run failed as asked ({retries[0]['error'][:160]}...); "
                f"it ran with {', '.join(r['then'] for r in retries)} ({Nk} steps per cycle, "
                f"integrator {used}); see points[] in moduli.json"
            )
        Gp_m, Gpp_m, se = _project(s, tt, w, amplitude, cycles, Nk, B, model.bath is not None)
        if se[2]:
            warns.append(f"omega = {w:.4g}: one member; the error bar is from {cycles} cycles")
        table.add(w, Gp_m, Gpp_m, se[0], se[1], "oscillatory")
        points.append(
            {
                "omega": float(w),
                "steps_per_cycle": Nk,
                "dt": 2 * math.pi / (w * Nk),
                "members": B,
                "integrator": used,
                "retries": retries,
            }
        )
        if on_point is not None:
            on_point(_with_info(table, info(False)))
        if progress:
            progress(
                f"omega = {w:.4g}: G' = {Gp_m:.5g}, G'' = {Gpp_m:.5g} "
                f"({Nk} steps/cycle, {transient}+{cycles} cycles, {B} member(s))"
            )
    return _with_info(table, info(True))


def _done_points(done: ModuliTable | None, omegas: np.ndarray) -> dict[int, tuple[dict, dict]]:
    """Frequency index -> (row, point) of a partial table's finished oscillatory frequencies;
    refuses a table whose frequencies are not the leading ones of ``omegas``."""
    if done is None:
        return {}
    rows = done.rows("oscillatory")
    pts = done.info.get("points", [])
    if len(pts) != len(rows) or len(rows) > len(omegas):
        raise ModelError(
            f"--resume: the partial table has {len(rows)} rows and {len(pts)} points for "
            f"{len(omegas)} frequencies; it is not a partial run of these frequencies"
        )
    for k, r in enumerate(rows):
        if r["omega"] != float(omegas[k]):
            raise ModelError(
                f"--resume: the partial table's frequency {k} is {r['omega']:.6g}, this run's "
                f"is {omegas[k]:.6g}; resume with the --omega it ran"
            )
    return {k: (r, pts[k]) for k, r in enumerate(rows)}


def _project(s, tt, w, amplitude, cycles, N, B, thermal):
    """``G'``, ``G''`` of the stress samples ``s`` (cycles N, B) at times ``tt``: per member and
    cycle, then the spread of the members (of the cycles with one member); ``(Gp, Gpp, (se',
    se'', from_cycles))``."""
    sn, cs = np.sin(w * tt), np.cos(w * tt)
    per = s.reshape(cycles, N, B)
    Gp_c = 2.0 / (amplitude * N) * np.einsum("cnb,cn->cb", per, sn.reshape(cycles, N))
    Gpp_c = 2.0 / (amplitude * N) * np.einsum("cnb,cn->cb", per, cs.reshape(cycles, N))
    Gp_m, Gpp_m = Gp_c.mean(0), Gpp_c.mean(0)
    if thermal and B >= 2:
        se = (Gp_m.std(ddof=1) / math.sqrt(B), Gpp_m.std(ddof=1) / math.sqrt(B), False)
    elif thermal and cycles >= 2:
        rt = math.sqrt(cycles)
        se = (Gp_c.std(ddof=1) / rt, Gpp_c.std(ddof=1) / rt, True)
    else:
        se = (0.0, 0.0, False)
    return float(Gp_m.mean()), float(Gpp_m.mean()), se


@dataclass
class _Drive:
    """The driven runs of one frequency (one, or two with the subtraction), retried on failure."""

    scene: Scene
    model: Model
    stress: BoundObservable
    amplitude: float
    cycles: int
    transient: int
    subtraction: bool
    B: int
    seed: int
    reporters: Callable | None
    start_label: str | None

    def with_retries(self, k: int, w: float, spec: IntegratorSpec, N: int, st: State, retry):
        """``(s, tt, options used, steps per cycle, retries)``; each try starts from ``st``
        with its own copy of the random stream, so the first is the run as asked."""
        ladder = _retries(spec) if retry else [({}, 1, "")]
        tried = []
        for opts, refine, what in ladder:
            Nk = N * refine
            sp = IntegratorSpec(
                type=spec.type, dt=2 * math.pi / (w * Nk), **{**spec.options, **opts}
            )
            start = State(q=st.q.copy(), t=0.0, step=0, rng=copy.deepcopy(st.rng))
            try:
                s, tt = self.run(k, w, sp, Nk, start)
            except NonFiniteError as e:  # Newton failed, non-finite or out of bounds
                tried.append((what or "as asked", e))
                continue
            retries = [
                {"tried": t, "error": str(e), "then": ladder[i + 1][2]}
                for i, (t, e) in enumerate(tried)
            ]
            return s, tt, {"type": sp.type, **sp.options}, Nk, retries
        what = f"oscillatory shear at omega = {w:.4g}, amplitude {self.amplitude:g}"
        e = tried[-1][1]
        if len(tried) > 1:
            what += " (tried " + "; ".join(t for t, _ in tried) + ")"
        _raise_driven(e, what)

    def run(self, k: int, w: float, spec: IntegratorSpec, N: int, st: State):
        """The stress samples of the measured cycles (cycles N, B) and their times."""
        dt = spec.dt
        run_w = RunSpec(
            t_end=(self.transient + self.cycles) * N * dt,
            burn_in=self.transient * N * dt,
            ensemble=self.B,
            seed=self.seed + k,
            sample_every=1,
        )
        # the subtraction technique: the same state and random stream driven with -gamma_0
        drives = [(self.amplitude, st.q, st.rng)]
        if self.subtraction:
            drives.append((-self.amplitude, st.q.copy(), copy.deepcopy(st.rng)))
        s = 0.0
        for sign, (amp, q0, rng) in enumerate(drives):
            sim = build_simulation(
                self.scene,
                self.model,
                self.reporters(k, w, sign) if self.reporters is not None else (),
                integrator=build_integrator(self.model, spec, self.scene.solver),
                run=run_w,
                observe=[],
                start=q0,
                start_label=self.start_label or default_start(self.model, run_w),
                rng=rng,
                extra_observables=[self.stress],
                protocol=OscillatoryStrain(self.model.imposed_strain, amp, w),
                bounds_every=N,  # once per cycle: the energy bound costs an energy per check
            )
            res = sim.run()
            part = res.samples[STRESS_KEY][self.transient * N + 1 :]
            s = part if sign == 0 else 0.5 * (s - part)
            tt = res.times[self.transient * N + 1 :]
        return s, tt


def _gk_resolution(
    tau_1: float | None, T: float, window: float
) -> tuple[float | None, bool, list[str]]:
    """Whether a Green-Kubo run of length ``T`` with correlation window ``window`` resolves the
    stress's slowest relaxation ``tau_1``; a truncated tail or a variance taken about a short
    run's own mean is a bias no error bar shows (t_run = 8.2e-4 against tau_1 = 3.7e-3 gave
    G' 4.7x too large).  ``tau_1`` is the run's (:attr:`femld.simulation.Simulation.tau_1`;
    this check supersedes its short-run caution).  Returns ``(tau_1, resolved, warnings)``."""
    resolved = tau_1 is None or (T >= GK_RUN_TAU * tau_1 and window >= GK_WINDOW_TAU * tau_1)
    if resolved:
        return tau_1, True, []
    return (
        tau_1,
        False,
        [
            f"green-kubo: the run (t_run = {T:.3g}, {T / tau_1:.3g} tau_1) or its correlation "
            f"window (t_max = {window:.3g}, {window / tau_1:.3g} tau_1) is short against the "
            f"slowest relaxation time tau_1 = {tau_1:.3g} (needed: {GK_RUN_TAU:g} and "
            f"{GK_WINDOW_TAU:g} tau_1): the stress variance and the correlation tail miss the "
            "slow modes, a bias no error bar shows, so these moduli are marked unresolved; run "
            f"longer (t_run >= {max(GK_RUN_TAU, 4 * GK_WINDOW_TAU) * tau_1:.3g} with the default "
            "window t_run / 4)"
        ],
    )


def _gk_dynamics(model: Model, spec: IntegratorSpec, summary: dict) -> list[str]:
    """Warnings where the run's dynamics are not the Langevin dynamics whose correlation the
    Green-Kubo formula needs: a Metropolis acceptance below :data:`GK_MIN_ACCEPTANCE`, or a
    theta-method (theta > 1/2) that damps the stiffest mode's variance by more than
    :data:`GK_MAX_DAMPING`."""
    out = []
    acc = summary.get("acceptance")
    if acc is not None and acc < GK_MIN_ACCEPTANCE:
        out.append(
            f"green-kubo: the {spec.type} acceptance is {acc:.3f} < {GK_MIN_ACCEPTANCE}: each "
            "rejected step stalls the chain, so its time correlations are not those of the "
            "Langevin dynamics and the moduli come out too stiff; these points are marked "
            "unresolved; lower integrator.dt until the acceptance is above "
            f"{GK_MIN_ACCEPTANCE} (femld validate prints it), or use --method oscillatory"
        )
    theta = float(spec.options.get("theta", 0.5))
    if acc is None and theta > 0.5 and model.n_red <= 4000:
        from ..timestep import time_scales

        h = time_scales(model).lambda_max * spec.dt
        damp = 1 - 1 / (1 + (theta - 0.5) * h)
        if damp > GK_MAX_DAMPING:
            out.append(
                f"green-kubo: {spec.type} theta = {theta:g} at dt = {spec.dt:.3g} damps the "
                f"stationary variance of the stiffest mode (lambda_max dt = {h:.3g}) by "
                f"{100 * damp:.3g} %, so the stress variance term is biased; these points are "
                "marked unresolved; use theta = 1/2, a step below "
                f"{GK_MAX_DAMPING / ((theta - 0.5) * h / spec.dt):.3g}, or the metropolis "
                "sampler at an acceptance above 0.9"
            )
    return out


def _with_info(table: ModuliTable, info: dict) -> ModuliTable:
    table.info.update(info)
    return table


def _driven_run(sim, what: str):
    """Run a rheology :class:`~femld.simulation.Simulation`; a failed or runaway step is
    reported with ``what`` (the frequency and amplitude) and the remedy, as the error the
    command line maps to its exit code (an interrupt passes through with its partial result).
    """
    try:
        return sim.run()
    except NonFiniteError as e:
        _raise_driven(e, what)


def _raise_driven(e: NonFiniteError, what: str):
    """``e`` as the error the command line maps to its exit code, with ``what`` and advice."""
    if isinstance(e, StepFailedError):
        raise ConvergenceError(
            f"{what}: {e}; a smaller --amplitude keeps the drive in the linear regime the "
            "moduli describe; otherwise lower integrator.dt or use tangent: per-member"
        ) from None
    raise RuntimeError(  # non-finite or out of its physical bounds
        f"{what}: {e}; raise --steps-per-cycle or lower integrator.dt; no moduli were "
        "written for this frequency"
    ) from None


def _burn_in(scene, model, spec: IntegratorSpec, st: State, T: float, n: int, w: float) -> State:
    """``n`` steps of implicit theta = 1 over time ``T`` at the starting strain, from ``st``;
    returns the end state at ``t = 0`` with the random stream where it is."""
    opts = {**spec.options, "theta": 1.0}
    sim = build_simulation(
        scene,
        model,
        integrator=build_integrator(
            model, IntegratorSpec(type="implicit", dt=T / n, **opts), scene.solver
        ),
        run=RunSpec(t_end=T, ensemble=st.q.shape[0], sample_every=n),
        observe=[],
        start=st.q,
        rng=st.rng,
    )
    end = _driven_run(sim, f"burn-in before omega = {w:.4g} (dt = {T / n:.4g})").state
    return State(q=end.q, t=0.0, step=0, rng=end.rng)


class _At(Reporter):
    """Calls ``fn(snapshot)`` at steps ``first, first + period, ...``."""

    def __init__(self, fn: Callable, first: int, period: int):
        super().__init__(period)
        self.fn, self.first, self.period = fn, int(first), int(period)

    def next_step(self, step: int, n_steps: int) -> int:
        j = max(0, -(-(step + 1 - self.first) // self.period))
        return min(self.first + j * self.period, n_steps)

    def wants(self, step: int, n_steps: int) -> bool:
        return step >= self.first and (step - self.first) % self.period == 0

    def report(self, sim, snap) -> None:
        self.fn(snap)


def _born(model: Model, q: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``d^2 U_eff / d gamma^2`` at fixed slow DOFs (B,): ``b^T K_t b``, less the relaxation
    of the drag-free (fast) DOFs, ``c_F^T K_FF^-1 c_F`` with ``c = G^T K_t b``."""

    Ke = model.elements.tangent_stiffness(model.element_dofs(model.full(q)))
    be = b.reshape(model.n_elements, -1)
    out = np.einsum("ei,beij,ej->b", be, Ke, be)
    F = model.fast_axial
    if not len(F):
        return out
    G = model.element_gather
    for k in range(len(q)):
        Kb = _block_diag(Ke[k])
        c = np.asarray(G.T @ (Kb @ b))[F]
        KFF = (G.T @ Kb @ G).tocsc()[F][:, F]
        out[k] -= c @ sparse_solve(KFF, c)
    return out


def _autocorrelation(s: np.ndarray) -> np.ndarray:
    """Per-member autocorrelation ``C(k) = <ds_n ds_{n+k}>`` (n, B) of the samples ``s`` (n, B)
    about each member's mean, by FFT (zero-padded: no wrap-around), unbiased per lag."""
    n = len(s)
    nfft = 1 << (2 * n - 1).bit_length()
    F = np.fft.rfft(s - s.mean(axis=0), n=nfft, axis=0)
    return np.fft.irfft(F * np.conj(F), n=nfft, axis=0)[:n] / (n - np.arange(n))[:, None]


def _gk_spec(scene: Scene, integrator: str | None, theta: float | None) -> IntegratorSpec:
    """The scene's integrator, or ``integrator`` (by name) at its step, with ``theta``."""
    spec = _integrator_spec(scene, "Green-Kubo")
    if integrator is None and theta is None:
        return spec
    opts = spec.options if integrator in (None, spec.type) else {}
    if theta is not None:
        opts = {**opts, "theta": float(theta)}
    return IntegratorSpec(type=integrator or spec.type, dt=spec.dt, **opts)


def _check_gk_model(model: Model) -> None:
    """Refuse a model Green-Kubo does not apply to (before any work)."""
    _check_model(model)
    if model.periodic is None:
        raise ModelError(
            "Green-Kubo moduli need a periodic cell (model.periodic): the plate protocol's "
            "fixed-strain ensemble has edge terms; use the oscillatory method there"
        )
    if model.bath is None:
        raise ModelError(
            "Green-Kubo moduli come from thermal fluctuations; add model.bath (or use the "
            "oscillatory method, which works at zero temperature)"
        )
    if model.imposed_strain != 0.0:
        raise ModelError("Green-Kubo moduli are taken about gamma = 0; set periodic.gamma: 0")


def green_kubo_moduli(
    scene: Scene,
    omegas: Sequence[float],
    *,
    t_run: float | None = None,
    t_max: float | None = None,
    every: int = 1,
    progress: Callable[[str], None] | None = None,
    integrator: str | None = None,
    theta: float | None = None,
) -> ModuliTable:
    """G', G'' from the equilibrium stress autocorrelation at ``gamma = 0`` (periodic cells;
    see the module docstring).  Runs ``scene.run.ensemble`` members for ``t_run`` (default
    ``scene.run.t_end``) from the equilibrium start, sampling every ``every`` steps; the
    correlation is integrated up to ``t_max`` (default a quarter of the run).  The dynamics
    are the scene's integrator, or ``integrator`` (by name) at the scene's step; ``theta``
    sets its theta."""
    spec = _gk_spec(scene, integrator, theta)
    model = scene.compile()
    _check_gk_model(model)
    run = scene.run
    if run is None and t_run is None:
        raise ModelError("Green-Kubo needs run.t_end (or t_run) and run.ensemble")
    B = 1 if run is None else int(run.ensemble)
    if B < 2:
        raise ModelError("Green-Kubo needs run.ensemble >= 2 members for its error bars")
    seed = 0 if run is None else int(run.seed)
    T = float(t_run if t_run is not None else run.t_end)
    dt = spec.dt
    n_steps = int(round(T / dt))
    n_samp = n_steps // every
    if n_samp < 64:
        raise ModelError(
            f"Green-Kubo: {n_samp} samples are too few; run longer or sample more often"
        )
    tau = every * dt
    nyq = math.pi / tau
    omegas = np.asarray(omegas, float)
    if np.any(omegas > nyq):
        raise ModelError(
            f"omega = {omegas.max():.4g} lies beyond the Nyquist limit pi / (every dt) = "
            f"{nyq:.4g} of the sampling; lower the largest --omega or sample more often"
        )
    stress, V, unit = stress_observable(model)
    kT = model.bath.kT
    b = strain_direction(model)
    q0 = initial_states(model, run) if run is not None else None
    born = np.zeros(B)
    # the Born term is a plain average: 256 evenly spaced samples give it to far below the
    # error of the correlation integral, at a fraction of the cost of one per sample
    born_every = max(1, n_samp // 256)
    n_born = 0

    def add_born(snap) -> None:
        nonlocal born, n_born
        born = born + _born(model, snap.q, b) / V
        n_born += 1

    reps = [_At(add_born, every, born_every * every)]
    if progress:
        tenth = max(1, n_samp // 10)
        reps.append(
            _At(
                lambda sn: progress(f"green-kubo: {sn.step // every}/{n_samp} samples"),
                tenth * every,
                tenth * every,
            )
        )
    sim = build_simulation(
        scene,
        model,
        reps,
        integrator=build_integrator(model, spec, scene.solver),
        run=RunSpec(t_end=n_samp * every * dt, ensemble=B, seed=seed, sample_every=every),
        observe=[],
        start=q0,
        start_label=None if q0 is None else default_start(model, run),
        extra_observables=[stress],
    )
    res = _driven_run(sim, "green-kubo")
    s = res.samples[STRESS_KEY][1:]  # the samples after each block of `every` steps
    born /= n_born
    acf = _autocorrelation(s)
    tmax = T / 4 if t_max is None else float(t_max)
    m = min(n_samp - 1, max(2, int(round(tmax / tau))))
    lags = np.arange(m + 1) * tau
    wts = np.full(m + 1, tau)
    wts[0] = wts[-1] = 0.5 * tau
    table = ModuliTable()
    tau_1, resolved, warns = _gk_resolution(sim.tau_1, T, m * tau)
    dyn = _gk_dynamics(model, spec, res.summary)
    resolved, warns = resolved and not dyn, warns + dyn
    for w in omegas:
        ker = np.exp(-1j * w * lags) * wts
        Gs = born - (V / kT) * acf[0] + 1j * w * (V / kT) * (ker @ acf[: m + 1])
        # the members' estimates are independent: their spread gives the error
        se_r = Gs.real.std(ddof=1) / math.sqrt(B)
        se_i = Gs.imag.std(ddof=1) / math.sqrt(B)
        table.add(w, Gs.real.mean(), Gs.imag.mean(), se_r, se_i, "green-kubo")
    table.info.update(
        {
            "green_kubo": {
                "t_run": T,
                "t_max": m * tau,
                "sample_interval": tau,
                "ensemble": B,
                "born_term": float(born.mean()),
                "stress_variance_term": float((V / kT) * acf[0].mean()),
                "tau_1": tau_1,
                "resolved": bool(resolved),
            },
            "stress_unit": unit,
            "warnings": warns,
        }
    )
    return table
