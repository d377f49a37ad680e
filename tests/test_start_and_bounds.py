"""Equilibrium start (``run.start``) and the physical-bounds guard of every run.

* The README's headline linear setting (hinged, n = 10, theta = 1/2, consistent noise,
  dt ~ tau_1, 1024 filaments, 111 steps) is at equipartition (10 kT) from its first sample:
  without a burn-in, and at the start itself.
* A run that leaves its physical bounds (energy, displacement) stops with a message of the
  non-finite state's shape, exit code 1, a partial summary marked as an error; a sane run is
  bitwise the same with and without the guard.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scenes import filament_scene

import femld
from femld.simulation import BoundsError, Simulation
from femld.timestep import time_scales

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from fig4_buckling import TAU1, buckling_scene  # noqa: E402


def _readme_linear(seed=1, start=None):
    d = filament_scene(n=10, noise="consistent", observe=("energy", "midpoint_w2"))
    tau = time_scales(femld.Scene.model_validate(d).compile()).tau_1
    d["integrator"] = {"type": "implicit", "dt": tau, "theta": 0.5}
    d["run"] = {"t_end": 111 * tau, "ensemble": 1024, "seed": seed, "sample_every": 1}
    if start:
        d["run"]["start"] = start
    return femld.Scene.model_validate(d)


def test_readme_linear_setting_is_at_equipartition_without_burn_in():
    res = femld.run_scene(_readme_linear())
    s = res.summary
    assert s["start"] == "equilibrium" and s["burn_in"] == 0.0
    E = s["observables"]["energy"]
    exact = 10.0  # n_red / 2 kT, 20 free DOFs
    assert E["sem"] < 0.01 * exact, f"standard error {E['sem']:.3g} above the 1 % budget"
    assert abs(E["mean"] - exact) < 0.02 * exact and abs(E["mean"] - exact) < 3 * E["sem"], (
        f"<energy> = {E['mean']:.4f} +/- {E['sem']:.4f} kT, equipartition {exact}: "
        f"{abs(E['mean'] - exact) / E['sem']:.2f} standard errors (limits 2 % and 3 SE)"
    )
    # the start itself (sample 0, 1024 independent exact draws) and the last sample
    for k in (0, -1):
        e = res.samples["energy"][k]
        se = e.std(ddof=1) / np.sqrt(len(e))
        assert abs(e.mean() - exact) < 3 * se, (
            f"sample {k}: <energy> = {e.mean():.3f} +/- {se:.3f}, equipartition {exact}"
        )


def test_reference_start_is_still_available():
    """``start: reference`` is the straight filament: zero energy at t = 0 (the old start,
    whose stiff modes theta = 1/2 leaves out of equilibrium: the issue this start fixes)."""
    res = femld.run_scene(_readme_linear(start="reference"))
    assert res.summary["start"] == "reference"
    assert np.all(res.samples["energy"][0] == 0.0)
    assert res.summary["observables"]["energy"]["mean"] < 5.0


def test_laplace_start_of_a_buckled_3d_filament_is_finite_and_near_equilibrium():
    """3D buckling has a zero mode (the buckled shape turning about the axis): it is not drawn,
    so the start is a sane state near the athermal minimum."""
    from femld.start import athermal_equilibrium, equilibrium_start

    d = buckling_scene(3.0, 3, 4, "consistent", 1e-3, 1.0, 0.0, 4, 1)
    model = femld.Scene.model_validate(d).compile()
    q0 = athermal_equilibrium(model)
    rng = np.random.default_rng(2)
    q = equilibrium_start(model, 256, rng)
    E = femld.assembly.total_energy(model, q)
    E0 = femld.assembly.total_energy(model, q0[None])[0]
    n_slow = model.n_red - len(model.fast_axial)
    # harmonic: <E - E0> = (drawn modes) kT / 2 <= n_slow / 2; far below the guard's bound
    assert np.all(np.isfinite(E)) and 0 < np.mean(E - E0) < 0.5 * n_slow + 1.0


# -- the bounds guard ----------------------------------------------------------------------------
def _stiff_pinned(dt_frac=0.01, ensemble=256):
    """A hard case: pinned filament with EA L / kT = 1e9 shortened by 1e-3 L, implicit
    theta = 1/2 at dt = 0.01 tau_1: the step runs away while staying finite."""
    d = buckling_scene(0.0, 2, 10, "consistent", dt_frac * TAU1, 25 * TAU1, 5 * TAU1, ensemble, 1)
    d["model"]["filaments"][0]["material"]["EA"] = 1e9
    d["model"]["supports"][1]["displacement"] = [-1e-3, 0.0]
    d["integrator"] = {"type": "implicit", "dt": dt_frac * TAU1, "theta": 0.5}
    d["run"]["start"] = "reference"
    return d


@pytest.mark.hard
def test_runaway_is_stopped_by_the_guard():
    sc = femld.Scene.model_validate(_stiff_pinned())
    with pytest.raises(BoundsError, match="left its physical bounds") as err:
        femld.run_scene(sc)
    msg = str(err.value)
    assert "between step" in msg and "ensemble member" in msg and "samples recorded" in msg
    assert err.value.result.summary["steps"] < 100


@pytest.mark.hard
def test_runaway_exits_1_with_a_partial_summary(tmp_path):
    p = tmp_path / "stiff.yaml"
    p.write_text(yaml.safe_dump(_stiff_pinned(ensemble=16)))
    out = tmp_path / "out"
    cp = subprocess.run(
        [sys.executable, "-m", "femld.cli", "run", str(p), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert cp.returncode == 1, cp.stderr
    assert "left its physical bounds" in cp.stderr and "Traceback" not in cp.stderr
    s = json.loads((out / "summary.json").read_text())
    assert "error" in s and "left its physical bounds" in s["error"]


@pytest.mark.parametrize("integrator", ["euler-maruyama", "implicit", "metropolis"])
def test_sane_run_is_bitwise_untouched_by_the_guard(integrator, monkeypatch):
    dt = 2e-9 if integrator == "euler-maruyama" else 2e-7  # explicit: below its limit
    d = filament_scene(n=6, EA=1e5, noise="consistent", dt=dt, t_end=400 * dt, ensemble=4)
    d["integrator"]["type"] = integrator
    sc = femld.Scene.model_validate(d)
    guarded = femld.run_scene(sc)
    monkeypatch.setattr(Simulation, "ENERGY_BOUND_KT", np.inf)
    monkeypatch.setattr(Simulation, "DISPLACEMENT_BOUND", np.inf)
    free = femld.run_scene(sc)
    assert guarded.state.q.tobytes() == free.state.q.tobytes()
    for k, v in guarded.samples.items():
        assert v.tobytes() == free.samples[k].tobytes()


def test_laplace_start_draws_the_long_modes_of_a_long_filament():
    """A mode is left undrawn only when its largest DOF excursion exceeds a tenth of the model;
    measured by the DOF-space norm instead, the lowest mode of a 64-element hinged filament
    (norm amplitude 6 x the limit) was never drawn.  Its variance at
    the start is kT / lambda_1 within 3 SE (2000 members)."""
    from femld.assembly import effective_hessian
    from femld.start import _largest_translation, athermal_equilibrium, equilibrium_start

    d = {
        "model": {
            "bath": {"kT": 0.05, "xi": 1.0, "noise": "consistent"},
            "filaments": [
                {
                    "id": "f",
                    "points": [[0.0, 0.0], [1.0, 0.0]],
                    "n_elements": 64,
                    "material": {"EI": 1.0, "EA": 1e4},
                }
            ],
            "supports": [
                {"type": "hinge", "filament": "f", "at": "start"},
                {"type": "hinge", "filament": "f", "at": "end"},
            ],
        }
    }
    model = femld.Scene.model_validate(d).compile()
    q0 = athermal_equilibrium(model)
    H = effective_hessian(model, q0)[0]
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    amp = np.sqrt(0.05 / lam[0])
    S = np.setdiff1d(np.arange(model.n_red), model.fast_axial)
    nodal = amp * _largest_translation(model, S, V[:, :1])[0]
    assert amp > 0.1 and nodal < 0.05, (amp, nodal)  # the two criteria disagree
    q = equilibrium_start(model, 2000, np.random.default_rng(5), q0)
    a = (q[:, S] - q0[S]) @ V[:, 0]
    var, se = a.var(ddof=1), a.var(ddof=1) * np.sqrt(2 / (len(a) - 1))
    assert abs(var - amp**2) < 3 * se, (
        f"lowest-mode variance {var:.4g} +- {se:.2g}, kT/lambda {amp**2:.4g}"
    )


def test_the_start_is_resolved_once_and_initial_state_has_no_side_effect():
    """``femld.start.default_start`` is the one start policy; ``build_simulation`` takes an
    explicit ``start=`` (with its label), ``rng=`` and ``extra_observables=``; building the
    initial state twice gives the same state and changes nothing on the Simulation."""
    from femld.api import build_simulation
    from femld.observables import compile_observables
    from femld.start import default_start

    sc = _readme_linear()
    model = sc.compile()
    assert default_start(model, sc.run) == "equilibrium"
    d = sc.to_dict()
    d["model"].pop("bath")
    d["model"]["drag"] = 1.0
    cold = femld.Scene.model_validate(d).compile()
    assert default_start(cold, sc.run) == "reference"

    sim = build_simulation(sc, model)
    a, b = sim.initial_state(), sim.initial_state()
    assert sim.start == "equilibrium" and np.array_equal(a.q, b.q)

    q0 = np.zeros((sc.run.ensemble, model.n_red))
    rng = np.random.Generator(np.random.PCG64(7))
    extra = compile_observables(model, [femld.ObservableSpec(name="end_to_end")])
    given = build_simulation(sc, model, start=q0, rng=rng, extra_observables=extra)
    st = given.initial_state()
    assert given.start == "given state" and st.rng is rng and np.array_equal(st.q, q0)
    assert [o.key for o in given.observables][-1] == extra[0].key
    named = build_simulation(sc, model, start=q0, start_label="equilibrium")
    assert named.start == "equilibrium"


def test_warnings_carry_a_code_that_callers_match_instead_of_the_wording():
    """Every caution is a :class:`femld.errors.RunWarning`: its text (what the summary file
    stores) and a stable code, with when it is known; the summary lists the codes."""
    from femld.errors import RunWarning

    d = _readme_linear().to_dict()
    d["run"].update(t_end=d["integrator"]["dt"], ensemble=8, start="reference")
    res = femld.run_scene(femld.Scene.model_validate(d))
    s = res.summary
    assert s["warning_codes"] == [w.code for w in s["warnings"]]
    assert {"short-run", "short-burn-in"} <= set(s["warning_codes"])
    assert all(isinstance(w, RunWarning) and w.known_at == "start" for w in s["warnings"][:2])
    assert json.loads(json.dumps(s["warnings"])) == [str(w) for w in s["warnings"]]
    with pytest.raises(ValueError, match="unknown warning code"):
        RunWarning("no-such-code", "text")
