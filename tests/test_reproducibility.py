"""Seeds reproduce runs exactly; a scene without bath or loads does none of that work."""

from __future__ import annotations

import numpy as np
from scenes import filament_scene

import femld
from femld.api import build_integrator, validate_scene
from femld.integrators.base import State


def result(**kw):
    return femld.run_scene(femld.Scene.model_validate(filament_scene(**kw)))


BASE = dict(n=6, dt=1e-9, t_end=2e-6, ensemble=4, sample_every=100)


def test_same_seed_identical_different_seed_different():
    a, b, c = result(seed=7, **BASE), result(seed=7, **BASE), result(seed=8, **BASE)
    assert np.array_equal(a.state.q, b.state.q)
    assert np.array_equal(a.samples["midpoint_w2"], b.samples["midpoint_w2"])
    assert not np.allclose(a.state.q, c.state.q)


def test_block_size_does_not_change_the_random_stream(monkeypatch):
    a = result(seed=3, **BASE)
    from femld.integrators.euler_maruyama import EulerMaruyama

    monkeypatch.setattr(EulerMaruyama, "BLOCK_FLOATS", 7)
    b = result(seed=3, **BASE)
    assert np.array_equal(a.state.q, b.state.q)


def test_no_bath_draws_no_random_numbers_and_ignores_seed():
    loads = [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0]}]
    runs = [result(bath=False, loads=loads, seed=s, **BASE) for s in (1, 2)]
    assert np.array_equal(runs[0].state.q, runs[1].state.q)
    scene = femld.Scene.model_validate(filament_scene(bath=False, loads=loads, **BASE))
    model = scene.compile()
    integ = build_integrator(model, scene.integrator)
    assert integ.n_random == 0
    st = State.initial(model, 2, seed=5)
    before = st.rng.bit_generator.state
    integ.advance(st, 50)
    assert st.rng.bit_generator.state == before, "the generator must not be touched"
    assert "thermal noise" not in " ".join(model.terms)


def test_no_loads_means_no_load_term():
    scene = femld.Scene.model_validate(filament_scene(**BASE))
    model = scene.compile()
    assert not model.has_loads and not np.any(model.f)
    integ = build_integrator(model, scene.integrator)
    assert integ._b is None
    assert "external loads" not in model.terms
    text = "\n".join(validate_scene(scene))
    assert "thermal noise (element)" in text and "external loads" not in text


def test_zero_temperature_relaxes_to_static_solution():
    loads = [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0]}]
    d = filament_scene(bath=False, loads=loads, n=4, dt=1.5e-8, t_end=0.002, ensemble=1)
    scene = femld.Scene.model_validate(d)
    res = femld.run_scene(scene)
    q, _ = femld.solve_scene(scene)
    assert np.allclose(res.state.q[0], q, rtol=1e-6)
