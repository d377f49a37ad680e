"""Reporter protocol: when reporters are called, what they get, and that close always runs."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import filament_scene

import femld
from femld.api import build_integrator
from femld.reporters import MemoryReporter


def sim_with(reporters, **kw):
    sc = femld.Scene.model_validate(
        filament_scene(n=4, dt=1e-8, t_end=1e-6, ensemble=3, sample_every=10, **kw)
    )
    model = sc.compile()
    return femld.Simulation(
        model, build_integrator(model, sc.integrator), sc.run, sc.observe, reporters=reporters
    )


def test_reporters_see_their_steps_and_the_last_one():
    a, b, final = MemoryReporter(every=7), MemoryReporter(every=25), MemoryReporter(every=0)
    sim = sim_with([a, b, final])
    res = sim.run()
    assert list(a.steps) == list(range(0, 100, 7)) + [100]
    assert list(b.steps) == [0, 25, 50, 75, 100]
    assert list(final.steps) == [100]
    assert np.array_equal(a.q[-1], res.state.q)
    assert a.closed and a.error is None
    # sampling for the summary is unchanged by the reporters
    assert len(res.times) == 11


def test_same_run_with_and_without_reporters_is_identical():
    r1 = sim_with([]).run()
    r2 = sim_with([MemoryReporter(every=3)]).run()
    assert np.array_equal(r1.state.q, r2.state.q)


def test_close_runs_when_the_run_fails(monkeypatch):
    from femld.integrators.euler_maruyama import EulerMaruyama
    from femld.simulation import NonFiniteError

    orig = EulerMaruyama.advance

    def poisoned(self, state, n):
        new = orig(self, state, n)
        if new.step >= 40:
            new.q[:] = np.nan
        return new

    monkeypatch.setattr(EulerMaruyama, "advance", poisoned)
    rep = MemoryReporter(every=10)
    with pytest.raises(NonFiniteError):
        sim_with([rep]).run()
    assert rep.closed and isinstance(rep.error, NonFiniteError)
    assert list(rep.steps) == [0, 10, 20, 30]
