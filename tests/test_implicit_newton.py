"""``implicit`` with ``solve: newton``: backward Euler solved to convergence.

The step minimises ``Phi(q) = E(q) + |q - q0|_C^2 / (2 dt) - (q - q0) . b / dt``; these tests
check that it solves its equation, that it is the linearised step to second order in dt, that
at dt -> infinity it is the static equilibrium, and the hard case it exists for: a closed,
nearly inextensible filament whose mean tension the linearised step shifts by ``2 sqrt(kT EA /
L)`` while the converged step keeps it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import filament_scene

from femld.api import build_integrator
from femld.errors import ConvergenceError, ModelError
from femld.integrators.base import State
from femld.integrators.implicit import PROJECTION_STRAIN_TOL
from femld.model import Model
from femld.networks.closed import closed_filament, closed_filament_states, stored_fraction
from femld.scene import IntegratorSpec, Material, Scene, ThermalBath
from femld.static import solve_static
from femld.theory.semiflexible import stored_length


def cantilever(load: float = 3.0) -> Model:
    """Co-rotational cantilever (12 elements, EI = 1, EA = 1e4) with a transverse tip load."""
    d = filament_scene(
        n=12,
        EI=1.0,
        EA=1e4,
        bath=False,
        bcs=("clamp", None),
        loads=[{"type": "point", "filament": "f1", "at": "end", "force": [0.0, load]}],
    )
    d["model"]["element_options"] = {"frame": "corotational"}
    return Scene.model_validate(d).compile()


def _step(model, dt, solve, q0):
    integ = build_integrator(model, IntegratorSpec(type="implicit", dt=dt, theta=1.0, solve=solve))
    return integ, integ.step(State.initial(model, len(q0), 0, q0=q0)).q


def test_a_huge_step_is_the_static_equilibrium():
    """dt -> infinity: the step potential is the energy, so one step from the straight state
    is the static solution of the strongly bent cantilever (tip load 3 EI / L^2, tip rotation
    ~1 rad) to the static solver's tolerance."""
    m = cantilever()
    ref = solve_static(m, tol=1e-12).q
    integ, q = _step(m, 1e9, "newton", np.zeros((1, m.n_red)))
    tip = np.abs(ref).max()
    assert tip > 0.3, tip  # a large deflection: the linearised step is far off
    assert np.abs(q[0] - ref).max() < 1e-7 * tip, np.abs(q[0] - ref).max()
    _, ql = _step(m, 1e9, "linear", np.zeros((1, m.n_red)))
    assert np.abs(ql[0] - ref).max() > 1e-2 * tip  # what the one linearised solve gives


def test_the_step_solves_backward_euler_to_its_tolerance():
    """The converged state satisfies ``C (q - q0) = W r(q)`` (athermal, W = dt on rows with
    drag, 1 on drag-free rows) to the force tolerance ``1e-9 EA``, at a step of ten times the
    slowest relaxation time."""
    m = cantilever()
    integ, q = _step(m, 1.0, "newton", np.zeros((1, m.n_red)))
    r = integ._fe.residual(q)
    G = integ._apply_C(q) - integ._w * r
    assert np.abs(G / integ._w).max() <= PROJECTION_STRAIN_TOL * 1e4 * (1 + 1e-12)
    assert integ.newton_steps == 1 and integ.newton_iterations >= 2


def test_options_are_checked_before_any_work():
    m = cantilever()
    for opts, words in [
        ({"theta": 0.5, "solve": "newton"}, "theta: 1"),
        ({"theta": 1.0, "solve": "newton", "tangent": "shared"}, "per-member"),
        ({"solve": "exact"}, "'linear'"),
    ]:
        with pytest.raises(ModelError, match=words):
            build_integrator(m, IntegratorSpec(type="implicit", dt=1e-3, **opts))


def test_a_step_that_does_not_converge_stops_the_run_and_keeps_the_samples(monkeypatch):
    from femld.integrators.implicit import Implicit
    from femld.simulation import NonFiniteError, Simulation, StepFailedError

    d = filament_scene(
        n=8, EI=1.0, EA=1e4, dt=1e-3, t_end=0.1, sample_every=5, integrator="implicit"
    )
    d["integrator"].update(theta=1.0, solve="newton")
    sc = Scene.model_validate(d)
    calls = {"n": 0}
    real = Implicit._newton

    def failing(self, q0, r0, rhs, step):
        calls["n"] += 1
        if step >= 30:
            raise ConvergenceError(f"implicit (solve: newton), step {step + 1}: test")
        return real(self, q0, r0, rhs, step)

    monkeypatch.setattr(Implicit, "_newton", failing)
    with pytest.raises(StepFailedError) as e:
        m = sc.compile()
        Simulation(m, build_integrator(m, sc.integrator), sc.run, sc.observe).run()
    assert isinstance(e.value, NonFiniteError)  # the CLI keeps what was recorded
    assert "step 31: test" in str(e.value) and "kept" in str(e.value)
    assert list(e.value.result.steps) == [0, 5, 10, 15, 20, 25, 30]


# -- the hard case: a closed, nearly inextensible filament ------------------------------------
def test_closed_filament_geometry_and_start():
    """The base strain shortens the period to L (1 - s) with s the drawn modes' stored
    fraction (k <= n / 4, exactly), and the start states close on it at zero mean strain."""
    bath = ThermalBath(kT=1.0, xi=1.0, xi_axial=1.0, noise="consistent")
    spec = closed_filament(Material(EI=1.0, EA=1e7), 64, bath=bath)
    m = Model.from_spec(spec)
    geo = m.periodic
    s = stored_fraction(1.0, 1.0, 1.0, 1.0, 64)
    assert abs(math.hypot(geo.box[0] * (1 + geo.gamma), geo.box[1]) - (1 - s)) < 1e-12
    partial = sum(1.0 / k**2 for k in range(1, 17)) / (4 * math.pi**2)  # modes k <= n / 4
    assert abs(s / partial - 1) < 1e-12, (s, partial)
    assert 0.95 < s / stored_length(1.0, 1.0, 1.0, 0.0, 2) < 1  # of all the modes' share
    q = closed_filament_states(m, 3, 1)
    eps = m.elements.axial_strain(m.element_dofs(m.full(q)))
    # the element's cubic shape is coarse for the finest drawn modes (q h = pi / 2): their
    # chords carry strains ~1e-4, which cancel along the contour to below 1e-5 on average
    assert np.abs(eps).max() < 2e-4, np.abs(eps).max()
    assert np.abs(eps.mean(axis=1)).max() < 1e-5, eps.mean(axis=1)
    assert len(m.X) == 64 and len(geo.pinned) == 1  # the ends are one node


def test_newton_keeps_the_mean_tension_of_a_closed_inextensible_filament():
    """A filament closed through the cell (L = l_p = 1, EA L^2 / kappa = 1e7, 64 elements),
    started on backward Euler's own stationary spectrum at dt = 1e-7 (a random step of 0.2
    element lengths).  On that curved constraint the linearised step leaves an O(|dq|^2)
    stretch every step, which the stiff axial modes turn into a mean tension of +6.3e3 =
    2.0 sqrt(kT EA / L) (measured with this set-up, 200 steps: 6298 +- 134); the converged
    step keeps the start's mean tension within 3 SE over 100 steps x 8 members (the SE of the
    member means, capped at 0.04 sqrt(kT EA / L) = 126)."""
    dt, EA, B = 1e-7, 1e7, 8
    bath = ThermalBath(kT=1.0, xi=1.0, xi_axial=1.0, noise="consistent")
    m = Model.from_spec(closed_filament(Material(EI=1.0, EA=EA), 64, bath=bath, dt=dt))
    q0 = closed_filament_states(m, B, 11, dt=dt)
    el = m.elements

    def tension(q):
        return (el.EA * el.axial_strain(m.element_dofs(m.full(q)))).mean(axis=1)

    scale = math.sqrt(bath.kT * EA / 1.0)
    integ = build_integrator(m, IntegratorSpec(type="implicit", dt=dt, theta=1.0, solve="newton"))
    st = State.initial(m, B, 3, q0=q0)
    rec = []
    for _ in range(20):
        st = integ.advance(st, 5)
        rec.append(tension(st.q))
    per_member = np.mean(rec, axis=0)
    se = per_member.std(ddof=1) / math.sqrt(B)
    shift = per_member.mean() - tension(q0).mean()
    assert se < 0.04 * scale, (se, scale)
    assert abs(shift) < 3 * se, (
        f"mean tension moved by {shift:.4g} +- {se:.2g} (1 SE of the member means) from the "
        f"start's; the linearised step moves it by about {2 * scale:.3g}"
    )
