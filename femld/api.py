"""One-call entry points that mirror the command line: run, solve, validate."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from . import registry
from ._version import __version__
from .errors import ModelError, SceneError
from .observables import compile_observables, evaluate
from .scene import IntegratorSpec, RunSpec, Scene
from .threads import limit, policy_line

__all__ = [
    "auto_dt",
    "build_integrator",
    "build_simulation",
    "check_accuracy",
    "run_scene",
    "solve_scene",
    "validate_scene",
]


def build_integrator(model, spec: IntegratorSpec, solver=None):
    """Instantiate the integrator named by ``spec`` for ``model`` (checks its stability);
    ``solver`` (a scene's :class:`~femld.scene.SolverSpec`) sets its linear-solver backend."""
    cls = registry.integrators.get(spec.type)
    integ = cls.from_spec(model, spec)
    if solver is not None:
        integ.set_linear_solver(solver.backend)
    return integ


def _require(scene: Scene, what: str, model=None):
    """The scene's ``what`` section, or a ModelError with an example that works: with the
    model at hand, the integrator example is the one femld would pick for it (``metropolis``
    with a bath on the nonlinear path, ``implicit`` otherwise) at its recommended dt."""
    val = getattr(scene, what)
    if val is None:
        example = {
            "integrator": "integrator: {type: implicit, dt: ...}",
            "run": "run: {t_end: 1.0e-3, ensemble: 16, seed: 1}",
        }[what]
        if what == "integrator" and model is not None:
            example = _integrator_example(model)
        raise ModelError(f"the scene has no '{what}' section; add e.g. `{example}`")
    return val


def _integrator_example(model) -> str:
    from .timestep import recommend_dt

    kind = "metropolis" if model.bath is not None and not model.linear else "implicit"
    theta = registry.integrators.get(kind).default_theta
    try:
        dt, _ = recommend_dt(model, kind, 0.01, theta)
    except (ModelError, ValueError, ArithmeticError):
        return f"integrator: {{type: {kind}, dt: ...}}"
    return f"integrator: {{type: {kind}, dt: {dt:.3g}}}"


def check_accuracy(accuracy: float, flag: str = "accuracy") -> float:
    """Refuse a target accuracy outside ``0 < accuracy < 0.5`` (ValueError naming ``flag``)."""
    a = float(accuracy)
    if not 0.0 < a < 0.5:
        raise ValueError(
            f"{flag} {accuracy:g}: give a relative accuracy between 0 and 0.5, e.g. 0.01 for "
            "1 %; it is the tolerated bias of the slowest mode's variance, and the time-step "
            "rules are first-order expansions in it that mean nothing near 1"
        )
    return a


def auto_dt(scene: Scene, model=None, accuracy: float = 0.01) -> Scene:
    """The scene with ``integrator.dt`` replaced by :func:`femld.timestep.recommend_dt`."""
    from .timestep import recommend_dt

    check_accuracy(accuracy)
    model = scene.compile() if model is None else model
    spec = _require(scene, "integrator")
    cls = registry.integrators.get(spec.type)
    cls.check_options(spec.options)
    theta = spec.options.get("theta", cls.default_theta)
    dt, _ = recommend_dt(model, spec.type, accuracy, theta)
    return scene.model_copy(update={"integrator": spec.model_copy(update={"dt": dt})})


def build_simulation(
    scene: Scene,
    model=None,
    reporters=(),
    progress: bool = False,
    *,
    integrator=None,
    run: RunSpec | None = None,
    observe=None,
    start=None,
    start_label: str | None = None,
    rng=None,
    extra_observables=(),
    protocol=None,
    bounds_every: int | None = None,
):
    """The run set-up every path shares: compile (unless ``model`` is given), build the
    integrator (unless ``integrator`` is given) and return the :class:`femld.simulation.
    Simulation` of the scene's ``run`` (or ``run``) sampling the scene's ``observe`` (or
    ``observe``).  ``femld run``, :func:`run_scene`, checkpoint resume, replay re-simulation,
    the sweep runner and the shear protocol's thermal levels all start here, so that they start
    from the same state and step the same way.

    ``start`` (B, n_red) replaces the start ``run.start`` asks for (``start_label`` is what the
    summary calls it, default "given state"), ``rng`` the random stream ``run.seed`` gives, and
    ``extra_observables`` (bound observables) are sampled besides ``observe``.  ``protocol``
    (:mod:`femld.protocols`) drives a time-dependent control, e.g. oscillatory shear, and
    ``bounds_every`` spaces the bounds checks of a run that samples every step."""
    from .simulation import Simulation

    model = scene.compile() if model is None else model
    if integrator is None:
        integrator = build_integrator(model, _require(scene, "integrator", model), scene.solver)
    run = _require(scene, "run") if run is None else run
    observe = scene.observe if observe is None else observe
    return Simulation(
        model,
        integrator,
        run,
        observe,
        progress=progress,
        reporters=reporters,
        start=start,
        start_label=start_label,
        rng=rng,
        extra_observables=extra_observables,
        protocol=protocol,
        bounds_every=bounds_every,
    )


def run_scene(scene: Scene, progress: bool = False, model=None, reporters=()):
    """Compile and run a scene; returns a :class:`femld.simulation.Result`."""
    return build_simulation(scene, model, reporters, progress).run()


def solve_scene(
    scene: Scene, model=None, branch: str = "stable"
) -> tuple[np.ndarray, dict[str, Any]]:
    """Static equilibrium; returns ``(q, summary)`` in the run summary format.

    The summary gives the lowest eigenvalue of the reduced tangent at the solution and
    ``stable: true|false`` (null above :data:`femld.static.STABILITY_MAX_DOFS` free DOFs).
    Newton from the reference state can end on an unstable equilibrium (the straight state of
    a filament compressed past buckling); with ``branch="stable"`` (default) the solve then
    leaves it along its softest mode for the lower neighbouring minimum
    (:func:`femld.static.stable_minimum`) and says so under ``"branch"``; ``branch="as-is"``
    keeps the unstable state, with a warning in ``summary["warnings"]``.
    """
    from .static import lowest_mode, solve_static, stable_minimum

    if branch not in ("stable", "as-is"):
        raise SceneError(f"branch = {branch!r}; use 'stable' (default) or 'as-is'")
    t0 = time.perf_counter()
    model = scene.compile() if model is None else model
    bound = compile_observables(model, scene.observe)
    res = solve_static(model)
    q, iterations, residual = res.q, res.iterations, res.residual
    lam, _, stable = lowest_mode(model, q) or (None, None, None)
    notes: dict[str, Any] = {"branch": "as solved (Newton from the reference state)"}
    warnings: list[str] = []
    if stable is False and branch == "stable":
        lam_saddle = lam
        q = stable_minimum(model, q)
        final = solve_static(model, q)  # polish the minimum to the solver's tolerance
        q, residual = final.q, final.residual
        iterations += final.iterations
        lam, _, stable = lowest_mode(model, q)
        notes = {
            "branch": "stable minimum: Newton ended on an unstable equilibrium (lowest "
            f"tangent eigenvalue {lam_saddle:.6g}), left along its softest mode for the lower "
            "neighbouring minimum",
            "unstable_lowest_eigenvalue": lam_saddle,
        }
    elif stable is False:
        warnings.append(
            f"the equilibrium is unstable (lowest tangent eigenvalue {lam:.6g} < 0): a saddle "
            "that any perturbation leaves; drop --branch as-is for the stable minimum"
        )
    x = model.full(q[None, :])
    vals = evaluate(model, bound, x)
    summary = {
        "observables": {
            k: {"mean": float(v[0]), "sem": 0.0, "n_samples": 1, "sem_method": "exact (static)"}
            for k, v in vals.items()
        },
        "steps": 0,
        "newton_iterations": iterations,
        "residual": residual,
        "lowest_eigenvalue": lam,
        "stable": stable,
        **notes,
        "wall_s": time.perf_counter() - t0,
        "solver": "direct (linear path)" if model.linear else "Newton (full model)",
        "element": model.spec.element,
        "n_elements": model.n_elements,
        "n_dofs": model.n_red,
        "femld_version": __version__,
    }
    if warnings:
        summary["warnings"] = warnings
    return q, summary


def validate_scene(scene: Scene, progress=None) -> list[str]:
    """Lines describing what the scene would simulate (raises on a bad scene).

    ``progress(text)``, when given, is told each phase as it starts (compile, time scales,
    the integrator's set-up with the exact sampler's pilot, the run checks): on a large network
    these take seconds to minutes, and ``femld validate`` shows them on a terminal.  The checks
    run under the one thread policy (:mod:`femld.threads`), as the run would."""
    say = progress or (lambda text: None)
    say("compiling the model")
    model = scene.compile()
    with limit(model.n_red):
        return _validate_lines(scene, model, say)


def _validate_lines(scene: Scene, model, say) -> list[str]:
    lines = model.summary_lines()
    lines.append(policy_line(model.n_red))
    compile_observables(model, scene.observe)
    if scene.observe:
        lines.append("observables: " + ", ".join(o.key for o in scene.observe))
    from .timestep import recommend_dt, time_scales

    ts = None
    if model.n_red <= 3000:
        say(f"time scales of {model.n_red} DOFs (dense eigensolve)")
        ts = time_scales(model)
        lines.append(
            f"time scales: tau_1 = {ts.tau_1:.6g} (slowest mode), explicit stability limit "
            f"2/lambda_max = {ts.explicit_limit:.6g} = {ts.explicit_limit / ts.tau_1:.3g} tau_1"
        )
        # every registered integrator lists the settings it recommends a dt for
        for name in registry.integrators.names():
            cls = registry.integrators.get(name)
            for label, opts in cls.dt_variants(model):
                dt, rule = recommend_dt(model, name, 0.01, opts.get("theta"), scales=ts)
                lines.append(
                    f"recommended dt for 1 % accuracy, {label}: {dt:.3g} ({dt / ts.tau_1:.3g} "
                    f"tau_1; {rule})"
                )
    if scene.integrator is not None:
        say(f"setting up integrator {scene.integrator.type} (a pilot of its proposal, if any)")
        integ = build_integrator(model, scene.integrator, scene.solver)
        lines += integ.describe()
        if integ.sparse_factorisations():
            from .linalg import pardiso_available, qdldl_available, resolve_backend

            have = "installed" if pardiso_available() else "not installed: pip install femld[mkl]"
            qd = "installed" if qdldl_available() else "not installed"
            lines.append(
                f"linear solver: {resolve_backend(integ.linear_solver, model.n_red)} "
                f"(solver.backend = {integ.linear_solver}; PARDISO {have}; qdldl {qd})"
            )
        if scene.run is not None:
            from .resources import available_memory, check_run_memory, fmt_bytes
            from .simulation import check_run_length, time_scale_warnings

            say("checking the run (length, memory, time scales)")
            n = check_run_length(scene.run, integ.dt)
            lines.append(
                f"run: {n} steps x ensemble {scene.run.ensemble} "
                f"(= {n * scene.run.ensemble * model.n_elements:.3g} element-steps)"
            )
            est = check_run_memory(model, integ, scene.run, len(scene.observe))
            avail = available_memory()
            lines.append(
                f"memory: about {fmt_bytes(est.total)}"
                + (f" of {fmt_bytes(avail)} available" if avail is not None else "")
            )
            if ts is not None:
                tau = ts.tau_1 if np.isfinite(ts.tau_1) and ts.tau_1 > 0 else None
            else:
                from .timestep import slowest_relaxation_time

                tau = slowest_relaxation_time(model)
            for w in time_scale_warnings(model, scene.run, tau):
                lines.append(f"warning: {w}")
    if model.bath is None:
        lines.append("bath: none (zero temperature: no random numbers are drawn)")
    return lines
