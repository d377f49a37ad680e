"""One-call entry points that mirror the command line: run, solve, validate."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from . import __version__, registry
from .model import ModelError
from .observables import compile_observables, evaluate
from .scene import IntegratorSpec, RunSpec, Scene

__all__ = ["auto_dt", "build_integrator", "run_scene", "solve_scene", "validate_scene"]


def build_integrator(model, spec: IntegratorSpec):
    """Instantiate the integrator named by ``spec`` for ``model`` (checks its stability)."""
    cls = registry.integrators.get(spec.type)
    return cls.from_spec(model, spec)


def _require(scene: Scene, what: str):
    val = getattr(scene, what)
    if val is None:
        example = {
            "integrator": "integrator: {type: euler-maruyama, dt: 1.0e-9}",
            "run": "run: {t_end: 1.0e-3, ensemble: 16, seed: 1}",
        }[what]
        raise ModelError(f"the scene has no '{what}' section; add e.g. `{example}`")
    return val


def auto_dt(scene: Scene, model=None, accuracy: float = 0.01) -> Scene:
    """The scene with ``integrator.dt`` replaced by :func:`femld.timestep.recommend_dt`."""
    from .timestep import recommend_dt

    model = scene.compile() if model is None else model
    spec = _require(scene, "integrator")
    theta = spec.options.get("theta", None if spec.type == "metropolis" else 0.5)
    dt, _ = recommend_dt(model, spec.type, accuracy, theta)
    return scene.model_copy(update={"integrator": spec.model_copy(update={"dt": dt})})


def run_scene(scene: Scene, progress: bool = False, model=None):
    """Compile and run a scene; returns a :class:`femld.simulation.Result`."""
    from .simulation import Simulation

    model = scene.compile() if model is None else model
    integ = build_integrator(model, _require(scene, "integrator"))
    run: RunSpec = _require(scene, "run")
    sim = Simulation(model, integ, run, scene.observe, progress=progress)
    return sim.run()


def solve_scene(scene: Scene, model=None) -> tuple[np.ndarray, dict[str, Any]]:
    """Static zero-temperature equilibrium; returns ``(q, summary)`` in the run summary format."""
    from .static import solve_static

    t0 = time.perf_counter()
    model = scene.compile() if model is None else model
    bound = compile_observables(model, scene.observe)
    res = solve_static(model)
    x = model.full(res.q[None, :])
    vals = evaluate(model, bound, x)
    summary = {
        "observables": {
            k: {"mean": float(v[0]), "sem": 0.0, "n_samples": 1, "sem_method": "exact (static)"}
            for k, v in vals.items()
        },
        "steps": 0,
        "newton_iterations": res.iterations,
        "residual": res.residual,
        "wall_s": time.perf_counter() - t0,
        "solver": "direct (linear path)" if model.linear else "Newton (full model)",
        "element": model.spec.element,
        "n_elements": model.n_elements,
        "n_dofs": model.n_red,
        "femld_version": __version__,
    }
    return res.q, summary


def validate_scene(scene: Scene) -> list[str]:
    """Lines describing what the scene would simulate (raises on a bad scene)."""
    model = scene.compile()
    lines = model.summary_lines()
    compile_observables(model, scene.observe)
    if scene.observe:
        lines.append("observables: " + ", ".join(o.key for o in scene.observe))
    from .timestep import recommend_dt, time_scales

    if model.n_red <= 3000:
        ts = time_scales(model)
        lines.append(
            f"time scales: tau_1 = {ts.tau_1:.6g} (slowest mode), explicit stability limit "
            f"2/lambda_max = {ts.explicit_limit:.6g} = {ts.explicit_limit / ts.tau_1:.3g} tau_1"
        )
        rules = [("euler-maruyama", 0.5), ("implicit", 0.5), ("implicit", 1.0)]
        if model.bath is not None:
            rules.append(("metropolis", None))
        for name, th in rules:
            dt, rule = recommend_dt(model, name, 0.01, th, scales=ts)
            label = name if th is None or name == "euler-maruyama" else f"{name} theta={th:g}"
            lines.append(
                f"recommended dt for 1 % accuracy, {label}: {dt:.3g} ({dt / ts.tau_1:.3g} "
                f"tau_1; {rule})"
            )
    if scene.integrator is not None:
        integ = build_integrator(model, scene.integrator)
        lines += integ.describe()
        if scene.run is not None:
            n = max(1, int(round(scene.run.t_end / integ.dt)))
            lines.append(
                f"run: {n} steps x ensemble {scene.run.ensemble} "
                f"(= {n * scene.run.ensemble * model.n_elements:.3g} element-steps)"
            )
    if model.bath is None:
        lines.append("bath: none (zero temperature: no random numbers are drawn)")
    return lines
