"""Every integrator keeps all it carries from step to step in its State: a run split into two
``advance`` calls at any step, or resumed from a checkpoint at any step, repeats the
uninterrupted run bitwise."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import Crash, CrashAt, copy_state, filament_scene

import femld
from femld.api import build_simulation
from femld.recording.checkpoint import CheckpointReporter, resume

N_STEPS = 24

#: every integrator option: (name, integrator type, options, scene keywords)
OPTIONS = [
    ("euler-maruyama", "euler-maruyama", {}, {}),
    ("implicit-0.5", "implicit", {"theta": 0.5}, {}),
    ("implicit-1", "implicit", {"theta": 1.0}, {}),
    (
        "implicit-exact",
        "implicit",
        {"theta": 1.0, "stationary": "exact"},
        {"noise": "consistent", "EA": None},
    ),
    ("implicit-per-member", "implicit", {"tangent": "per-member"}, {}),
    ("implicit-shared-3", "implicit", {"tangent": "shared", "tangent_every": 3}, {}),
    ("finite-axial-drag", "finite-axial-drag", {}, {"xi_axial": 0.5}),
    ("metropolis-0.5", "metropolis", {"theta": 0.5}, {}),
    ("metropolis-1", "metropolis", {"theta": 1.0}, {}),
]


def scene(kind: str, options: dict, kw: dict) -> femld.Scene:
    kw = {"EA": 1e3, **kw}  # EA: the nonlinear path, where the tangent changes along the run
    d = filament_scene(n=4, dt=1e-8, t_end=N_STEPS * 1e-8, ensemble=2, sample_every=4, **kw)
    d["integrator"] = {"type": kind, "dt": 1e-8, **options}
    d["run"]["start"] = "reference"
    return femld.Scene.model_validate(d)


@pytest.fixture(scope="module", params=OPTIONS, ids=[o[0] for o in OPTIONS])
def case(request):
    _, kind, options, kw = request.param
    sc = scene(kind, options, kw)
    model = sc.compile()
    assert model.linear == (kw.get("EA", 1e3) is None)
    sim = build_simulation(sc, model)
    st0 = sim.initial_state()
    whole = sim.integrator.advance(copy_state(st0), N_STEPS)
    return sc, model, st0, whole, sim.run()


def _fresh_integrator(sc, model):
    return build_simulation(sc, model).integrator


@settings(max_examples=5, deadline=None)
@given(split=st.integers(1, N_STEPS - 1))
def test_two_advance_calls_equal_one(case, split):
    sc, model, st0, whole, _ = case
    integ = _fresh_integrator(sc, model)  # no cache carried over from the reference run
    half = integ.advance(copy_state(st0), split)
    again = _fresh_integrator(sc, model).advance(half, N_STEPS - split)
    assert again.step == whole.step
    assert again.q.tobytes() == whole.q.tobytes()
    if whole.accepted is not None:
        assert again.accepted.tobytes() == whole.accepted.tobytes()


@settings(max_examples=3, deadline=None)
@given(at=st.integers(1, N_STEPS - 1))
def test_checkpoint_resume_is_bitwise(case, at):
    sc, model, _, _, ref = case
    with tempfile.TemporaryDirectory() as tmp:
        ck = Path(tmp) / "ck.npz"
        sim = build_simulation(sc, model, [CheckpointReporter(ck, at, scene=sc), CrashAt(at)])
        with pytest.raises(Crash):
            sim.run()
        r = resume(ck)
    assert r.result.state.step == ref.state.step
    assert r.result.state.q.tobytes() == ref.state.q.tobytes()
