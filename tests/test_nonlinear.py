"""Extensible (von Karman) model: fast-axial Euler-Maruyama scheme at zero temperature."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import filament_scene

import femld
from femld.assembly import total_energy
from femld.static import solve_static

EI, EA, L = 100.0, 1e6, 1.0
EPS_C = np.pi**2 * EI / (EA * L**2)


def compressed(ratio, n=4, bath=False, loads=(), **kw):
    d = filament_scene(n=n, EA=EA, bath=bath, loads=list(loads), **kw)
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [-ratio * EPS_C * L, 0.0],
    }
    return femld.Scene.model_validate(d)


def test_axial_dofs_are_the_fast_set_and_have_no_drag():
    m = compressed(1.0).compile()
    assert len(m.fast_axial) == 3
    C = m.C.toarray()
    assert np.all(C[np.ix_(m.fast_axial, m.fast_axial)] == 0.0)


def test_straight_compressed_filament_carries_EA_eps_at_zero_temperature():
    sc = compressed(0.5, dt=1e-8, t_end=1e-6, observe=("axial_force",))
    res = femld.run_scene(sc)
    F = res.summary["observables"]["axial_force"]["mean"]
    assert F == pytest.approx(EA * 0.5 * EPS_C, rel=1e-10)


def test_relaxation_energy_decreases_monotonically_to_buckled_static_state():
    """Post-buckling (eps = 3 eps_c) from a slightly perturbed start, zero temperature."""
    load = [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0]}]
    sc = compressed(
        3.0, loads=load, dt=1.5e-8, t_end=1e-3, sample_every=1000, observe=("energy", "axial_force")
    )
    model = sc.compile()
    from femld.api import build_integrator
    from femld.integrators.base import State

    integ = build_integrator(model, sc.integrator)
    st = State.initial(model, 1, 0)
    energies = []
    for _ in range(70):  # 70 x 1000 steps = 1.05e-3 ~ 10 tau_1: growth, then settling
        st = integ.advance(st, 1000)
        energies.append(total_energy(model, st.q)[0])
    dE = np.diff(energies)
    assert np.all(dE <= 1e-12 * abs(energies[0])), "energy must not increase"
    assert energies[-1] < energies[0] - 1.0, "the filament must have buckled"
    static = solve_static(model, q0=st.q[0])
    assert np.allclose(st.q[0], static.q, rtol=1e-4, atol=1e-9 * np.abs(static.q).max())
    from femld.observables import compile_observables, evaluate
    from femld.scene import ObservableSpec

    obs = compile_observables(model, [ObservableSpec(name="axial_force")])
    F = evaluate(model, obs, model.full(static.q[None]))["axial_force"][0]
    Fc = np.pi**2 * EI / L**2
    # shallow post-buckling: F close to the Euler load (the transverse load lowers it a bit)
    assert 0.98 < F / Fc < 1.05, f"post-buckling force {F / Fc:.4f} F_c0"


def test_finite_axial_drag_refuses_zero_axial_drag_and_states_its_limit():
    from femld.api import build_integrator
    from femld.integrators.base import StabilityError

    sc = compressed(0.0, bath=True, dt=1e-9, t_end=1e-8)
    spec = sc.integrator.model_copy(update={"type": "finite-axial-drag"})
    with pytest.raises(femld.ModelError, match="xi_axial > 0"):
        build_integrator(sc.compile(), spec)
    sc = compressed(0.0, bath=True, xi_axial=0.5, dt=1e-6, t_end=1e-8)
    spec = sc.integrator.model_copy(update={"type": "finite-axial-drag"})
    model = sc.compile()
    assert len(model.fast_axial) == 0
    with pytest.raises(StabilityError) as e:
        build_integrator(model, spec)
    limit = float(str(e.value).split("= ")[2].split(" ")[0])
    # the axial modes set it: 2 / lambda_ax with lambda_ax ~ 12 EA / (xi_ax dx^2) at most
    assert 2 * 0.5 * 0.25**2 / (12 * EA) < limit < 2 * 0.5 * 0.25**2 / EA
    ok = spec.model_copy(update={"dt": 0.9 * limit})
    integ = build_integrator(model, ok)
    from femld.integrators.base import State

    st = integ.advance(State.initial(model, 2, 1), 2000)
    assert np.all(np.isfinite(st.q)) and np.abs(st.q).max() < 0.1


@pytest.mark.parametrize(
    "points", [((0, 0), (1, 0)), ((0, 0), (0.6, 0.8)), ((0, 0, 0), (0.3, 0.4, 0.5))]
)
def test_fast_force_evaluator_equals_element_assembly(points):
    from femld.assembly import ForceEvaluator, internal_force

    d = filament_scene(n=5, EA=EA, points=points)
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [-0.003] + [0.0] * (len(points[0]) - 1),
    }
    m = femld.Scene.model_validate(d).compile()
    fe = ForceEvaluator(m)
    assert fe.quadratic and fe.stretch
    q = 1e-2 * np.random.default_rng(0).standard_normal((7, m.n_red))
    r_fast = fe.residual(q)
    r_ref = m.f - internal_force(m, q)
    assert np.allclose(r_fast, r_ref, rtol=1e-12, atol=1e-12 * np.abs(r_ref).max())


def critical_load(n):
    """Discrete Euler load: smallest P with K_b v = P G_geo v on the slow (transverse) DOFs."""
    import scipy.linalg as sla

    from femld.assembly import tangent_stiffness

    m = compressed(0.0, n=n).compile()
    slow = np.setdiff1d(np.arange(m.n_red), m.fast_axial)
    K0 = tangent_stiffness(m, np.zeros(m.n_red)).toarray()
    # a compressed straight state: the tangent changes by -N G_geo on the slow DOFs
    m1 = compressed(1e-3, n=n).compile()
    from femld.integrators.euler_maruyama import EulerMaruyama

    integ = EulerMaruyama(m1, 1e-12)
    q = np.zeros((1, m1.n_red))
    q[:, m1.fast_axial] += sla.cho_solve(integ._Hcho, integ._fe.residual(q)[:, m1.fast_axial].T).T
    K1 = tangent_stiffness(m1, q[0]).toarray()
    N = EA * 1e-3 * EPS_C  # compressive force of the straight state
    Gg = (K0 - K1)[np.ix_(slow, slow)] / N
    return sla.eigh(K0[np.ix_(slow, slow)], Gg, eigvals_only=True, subset_by_index=[0, 0])[0]


def test_discrete_euler_load_converges_at_fourth_order():
    ns = np.array([2, 4, 8, 16])
    Pc = np.pi**2 * EI / L**2
    err = np.array([critical_load(int(n)) / Pc - 1 for n in ns])
    assert np.all(err > 0), "the Hermite model is stiffer than the continuum"
    slope = np.polyfit(np.log(ns), np.log(err), 1)[0]
    assert slope == pytest.approx(-4.0, abs=0.3), f"convergence rate {slope:.2f}, expected -4"


def test_3d_filament_in_a_plane_behaves_like_2d():
    """Same noise-free relaxation under an in-plane load: identical in-plane motion."""
    load2 = [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0]}]
    load3 = [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0, 0.0]}]
    kw = dict(
        n=4,
        EA=EA,
        bath=False,
        dt=1e-8,
        t_end=2e-4,
        sample_every=1000,
        observe=("midpoint_deflection", "axial_force", "energy"),
    )
    r2 = femld.run_scene(femld.Scene.model_validate(filament_scene(loads=load2, **kw)))
    r3 = femld.run_scene(
        femld.Scene.model_validate(filament_scene(loads=load3, points=((0, 0, 0), (1, 0, 0)), **kw))
    )
    for key in ("midpoint_deflection", "axial_force", "energy"):
        a, b = r2.samples[key], r3.samples[key]
        assert np.allclose(a, b, rtol=1e-9, atol=1e-14 * np.abs(a).max()), key


@pytest.mark.parametrize("dim", [2, 3])
def test_condensed_step_equals_paper_two_stage_step(dim):
    """Closed-form axial elimination reproduces the explicit two-stage scheme (Eqs. 13-18)."""
    from femld.api import build_integrator
    from femld.integrators.base import State

    pts = ((0, 0), (1, 0)) if dim == 2 else ((0, 0, 0), (1, 0, 0))
    d = filament_scene(n=5, EA=EA, points=pts, noise="consistent", dt=5e-9, t_end=1e-5)
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [-2 * EPS_C] + [0.0] * (dim - 1),
    }
    sc = femld.Scene.model_validate(d)
    model = sc.compile()
    a = build_integrator(model, sc.integrator)
    b = build_integrator(model, sc.integrator)
    assert a._cond is not None
    b._cond = None  # force the literal two-stage step
    qa = a.advance(State.initial(model, 3, 5), 2000).q
    qb = b.advance(State.initial(model, 3, 5), 2000).q
    # the two-stage state holds the axial DOFs equilibrated before the last transverse update;
    # one more axial solve (step 1) brings them to the condensed state's values
    qb = qb + b._fe.residual(qb) @ b._Hfull
    assert np.allclose(qa, qb, rtol=1e-8, atol=1e-10 * np.abs(qb).max())
