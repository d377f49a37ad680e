"""Zero-variance (Stein) control variates: unbiasedness, variance cut, gradients, scene keys.

Samples are drawn directly from known distributions with seeded generators: exact Gaussian
samples ``N(q_bar, kT K^-1)`` of a linear model, and the Laplace approximation
``N(q0, kT K_t(q0)^-1)`` of a thermal network (fast DOFs re-equilibrated); where the
``metropolis`` integrator is registered, also a short exact-sampling run.  Bias tolerances are
three standard errors of the mean (``std / sqrt(N)`` of independent draws, or the spread of the
ensemble members' time averages).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scenes import filament_scene

import femld
from femld import registry
from femld.assembly import FastEquilibrium
from femld.estimators import AthermalExpansion, fd_gradient, zero_variance_valid
from femld.model import ModelError
from femld.networks.shear import sheared
from femld.observables import compile_observables, evaluate
from femld.scene import (
    Filament,
    Material,
    ModelSpec,
    ObservableSpec,
    RigidCrosslink,
    Scene,
    ThermalBath,
)

ZV = "zero-variance"


def both(*names):
    """Plain and zero-variance specs of each observable name."""
    return [ObservableSpec(name=n, estimator=e) for n in names for e in ("plain", ZV)]


def loaded_filament(bath=True, noise="consistent"):
    """Hinged linear filament under a load that bends it far beyond its thermal excursions
    (elastic energy ~1.7e4 kT), so that the harmonic part dominates the energy's fluctuation."""
    d = filament_scene(
        n=8,
        EI=1e4,
        noise=noise,
        bath=bath,
        loads=[{"type": "distributed", "filament": "f1", "q": [0.0, -2e5]}],
    )
    return Scene.model_validate(d)


def exact_samples(model, n, seed):
    """Independent draws of ``N(K^-1 f, kT K^-1)``, the exact Boltzmann distribution."""
    K = model.K.toarray()
    qbar = np.linalg.solve(K, model.f)
    L = np.linalg.cholesky(np.linalg.inv(K))
    rng = np.random.default_rng(seed)
    kT = model.bath.kT
    return qbar, qbar + np.sqrt(kT) * rng.standard_normal((n, model.n_red)) @ L.T


def frame(kT=1e-2, h=0.25, gamma=0.05):
    """Two co-rotational columns joined by a beam at half height, sheared by ``gamma``."""
    mat = Material(EI=1.0, EA=1e3)
    fils = [
        Filament(id="a", points=[[0, 0], [0, 0.5], [0, 1]], element_size=h, material=mat),
        Filament(id="b", points=[[1, 0], [1, 0.5], [1, 1]], element_size=h, material=mat),
        Filament(id="h", points=[[0, 0.5], [1, 0.5]], element_size=h, material=mat),
    ]
    mid = fils[0].vertex_nodes()[1]
    xl = [
        RigidCrosslink(type="rigid", nodes=[("a", mid), ("h", "start")]),
        RigidCrosslink(type="rigid", nodes=[("b", mid), ("h", "end")]),
    ]
    spec = ModelSpec(
        filaments=fils,
        crosslinks=xl,
        element_options={"frame": "corotational"},
        bath=None if kT is None else ThermalBath(kT=kT, xi=1.0),
    )
    return sheared(spec, gamma)


def sem(v):
    return float(v.std(ddof=1) / np.sqrt(len(v)))


# -- unbiasedness and exact cancellation on a linear model ---------------------------------------


def test_linear_model_exact_samples_unbiased_and_harmonic_part_cancels():
    model = loaded_filament().compile()
    bound = compile_observables(model, both("energy", "midpoint_deflection"))
    N = 20000
    qbar, q = exact_samples(model, N, seed=7)
    v = evaluate(model, bound, model.full(q))
    # <U> = U(q_bar) + kT/2 tr(K_U K^-1), K_U the Hessian of the elastic energy (here K itself)
    xbar = model.full(qbar[None])
    E_bar = model.elements.energy(model.element_dofs(xbar)).sum()
    K = model.K.toarray()
    exact = E_bar + 0.5 * model.bath.kT * np.trace(K @ np.linalg.inv(K))
    for key in ("energy", "energy:zv"):
        m, s = v[key].mean(), sem(v[key])
        assert abs(m - exact) < 3 * s, (
            f"<{key}> = {m:.8g} +/- {s:.3g} (1 SE of {N} exact draws) differs from the exact "
            f"{exact:.8g} by {abs(m - exact) / s:.2f} SE (limit 3)"
        )
    cut = v["energy"].var() / v["energy:zv"].var()
    # harmonic part 2 kT U(q_bar) removed; the chi-square part n kT^2 / 2 stays
    assert cut > 1000, f"energy variance cut {cut:.3g}x, expected ~{4 * E_bar / model.n_red:.3g}"
    assert v["energy:zv"].var() == pytest.approx(0.5 * model.n_red, rel=0.05), (
        "the zv energy keeps the chi-square variance n kT^2 / 2 (5 % ~ 3.5 SE of a variance)"
    )
    # a linear observable on a linear model: the estimator is the exact mean in every draw
    w_exact = float(xbar[0] @ femld.observables.midpoint_selectors(model)[0])
    wz = v["midpoint_deflection:zv"]
    assert np.abs(wz - w_exact).max() < 1e-12 * abs(w_exact), "not constant to round-off"
    assert v["midpoint_deflection"].std() > 1e-4 * abs(w_exact)


def test_prescribed_displacement_on_the_linear_path_keeps_the_mean():
    """The linear path folds x0 into f: the residual is f - K q (regression guard)."""
    d = filament_scene(n=6, EI=100.0, noise="consistent")
    d["model"]["supports"][1] = {
        "type": "prescribed",
        "filament": "f1",
        "at": "end",
        "displacement": [0.0, 0.1],
    }
    model = Scene.model_validate(d).compile()
    bound = compile_observables(model, both("midpoint_deflection"))
    qbar, q = exact_samples(model, 200, seed=3)
    v = evaluate(model, bound, model.full(q))
    w_exact = float(model.full(qbar[None])[0] @ femld.observables.midpoint_selectors(model)[0])
    assert np.allclose(v["midpoint_deflection:zv"], w_exact, rtol=1e-12, atol=0)


def test_zv_through_a_run_on_a_linear_model_with_exact_stationary_sampling():
    """Wiring through Simulation: implicit theta = 1/2 with consistent noise samples the exact
    distribution of a linear model; the zv deflection is its exact mean in every sample."""
    d = filament_scene(
        n=6,
        EI=100.0,
        noise="consistent",
        dt=1e-4,
        t_end=5e-3,
        ensemble=4,
        seed=5,
        sample_every=5,
        integrator="implicit",
        loads=[{"type": "distributed", "filament": "f1", "q": [0.0, -10.0]}],
        observe=[
            "midpoint_deflection",
            {"name": "midpoint_deflection", "estimator": ZV},
        ],
    )
    d["integrator"]["theta"] = 0.5
    scene = Scene.model_validate(d)
    model = scene.compile()
    res = femld.run_scene(scene, model=model)
    obs = res.summary["observables"]
    qbar = np.linalg.solve(model.K.toarray(), model.f)
    w_exact = float(model.full(qbar[None])[0] @ femld.observables.midpoint_selectors(model)[0])
    assert obs["midpoint_deflection:zv"]["mean"] == pytest.approx(w_exact, rel=1e-10)
    assert obs["midpoint_deflection:zv"]["sem"] < 1e-10 * abs(w_exact)
    assert obs["midpoint_deflection"]["sem"] > 1e-4 * abs(w_exact)
    integ = femld.api.build_integrator(model, scene.integrator)
    assert zero_variance_valid(model, integ) is None


# -- variance cut on a thermal network -------------------------------------------------------------


def test_network_shear_force_variance_cut_on_laplace_samples():
    model = femld.Model.from_spec(frame(kT=1e-2))
    bound = compile_observables(model, both("shear_force", "shear_stress"))
    ex = bound[1].control.expansion
    assert bound[3].control.expansion is ex, "one static solve and factorisation per compile"
    kT = model.bath.kT
    N = 4000
    L = np.linalg.cholesky(np.linalg.inv(ex.K.toarray()))
    rng = np.random.default_rng(11)
    q = ex.q0 + np.sqrt(kT) * rng.standard_normal((N, model.n_red)) @ L.T
    q, r = FastEquilibrium(model, model.fast_axial).solve(q)  # slow DOFs kept, fast relaxed
    assert np.abs(r[:, model.fast_axial]).max() < 1e-9
    v = evaluate(model, bound, model.full(q))
    for key in ("shear_force", "shear_stress"):
        cut = v[key].var() / v[f"{key}:zv"].var()
        assert cut >= 100, f"{key}: variance cut {cut:.3g}x on {N} Laplace draws (need 100x)"
    H = model.shear.height
    assert np.allclose(v["shear_stress:zv"], v["shear_force:zv"] / H**2, rtol=1e-12)
    # at the equilibrium itself r = 0, so the estimator is the observable
    x0 = model.full(ex.q0[None])
    assert evaluate(model, bound, x0)["shear_force:zv"][0] == pytest.approx(
        bound[1].control.at_equilibrium, rel=1e-12
    )


@pytest.mark.skipif(
    "metropolis" not in registry.integrators.names(), reason="no metropolis integrator"
)
def test_network_shear_force_under_exact_sampling():
    """A short Metropolis run (exact sampling of exp(-U_eff/kT)): the zv and plain means agree
    within 3 combined SE and the zv variance is at least 100x smaller."""
    scene = Scene(
        model=frame(kT=1e-2),
        integrator=femld.IntegratorSpec(type="metropolis", dt=1e-2),
        run=femld.RunSpec(t_end=2.0, burn_in=0.4, ensemble=32, seed=4, sample_every=2),
        observe=both("shear_force"),
    )
    model = scene.compile()
    res = femld.run_scene(scene, model=model)
    obs = res.summary["observables"]
    p, z = obs["shear_force"], obs["shear_force:zv"]
    se = np.hypot(p["sem"], z["sem"])
    assert abs(p["mean"] - z["mean"]) < 3 * se, (
        f"plain {p['mean']:.5g} +/- {p['sem']:.2g} and zv {z['mean']:.5g} +/- {z['sem']:.2g} "
        f"(1 SE, ensemble spread) differ by {abs(p['mean'] - z['mean']) / se:.2f} SE (limit 3)"
    )
    cut = res.samples["shear_force"].var() / res.samples["shear_force:zv"].var()
    assert cut >= 100, f"variance cut {cut:.3g}x under exact sampling (need 100x)"
    integ = femld.api.build_integrator(model, scene.integrator)
    assert zero_variance_valid(model, integ) is None


# -- gradients ------------------------------------------------------------------------------------


def _perturbed(model, q0, scale, seed):
    rng = np.random.default_rng(seed)
    return q0 + scale * rng.standard_normal(model.n_red)


@pytest.mark.parametrize(
    "name,filament",
    [
        ("energy", None),
        ("energy", "h"),
        ("shear_force", None),
        ("shear_stress", None),
        ("midpoint_deflection", "a"),
        ("midpoint_w2", "a"),
    ],
)
def test_analytic_gradients_match_finite_differences_on_a_network(name, filament):
    model = femld.Model.from_spec(frame(kT=1e-2))
    obs = registry.observables.get(name)
    assert obs.grad is not None
    fi = None if filament is None else [m.id for m in model.filaments].index(filament)
    q = _perturbed(model, AthermalExpansion(model).q0, 1e-2, seed=13)  # away from equilibrium
    g = obs.grad(model, q, fi)
    g_fd = fd_gradient(model, lambda x: obs.fn(model, x, fi), q)
    scale = np.abs(g).max()
    assert scale > 0
    err = np.abs(g - g_fd).max() / scale
    assert err < 1e-6, f"{name}: analytic vs central FD gradient differ by {err:.2g} (rel.)"


def test_energy_gradient_on_the_linear_path_with_loads():
    model = loaded_filament().compile()
    obs = registry.observables.get("energy")
    q = _perturbed(model, np.zeros(model.n_red), 1e-2, seed=17)
    g = obs.grad(model, q, None)
    assert np.allclose(g, model.K @ q, rtol=1e-12, atol=1e-12 * np.abs(g).max())
    g_fd = fd_gradient(model, lambda x: obs.fn(model, x, None), q)
    assert np.abs(g - g_fd).max() < 1e-6 * np.abs(g).max()


def test_finite_difference_default_gives_the_same_estimator():
    """end_to_end has no analytic gradient: the FD default is used and works."""
    model = femld.Model.from_spec(frame(kT=1e-2))
    assert registry.observables.get("end_to_end").grad is None
    (b,) = compile_observables(
        model, [ObservableSpec(name="end_to_end", filament="h", estimator=ZV)]
    )
    assert b.key == "end_to_end[h]:zv"
    assert np.all(np.isfinite(b.control.y)) and np.abs(b.control.y).max() > 0
    assert np.all(b.control.y[model.fast_axial] == 0.0), "no control on the drag-free DOFs"


# -- scene keys, round trip, refusals --------------------------------------------------------------


def test_keys_and_yaml_round_trip():
    d = filament_scene(
        observe=[
            "energy",
            {"name": "energy", "estimator": ZV},
            {"name": "energy", "filament": "f1", "estimator": ZV},
            {"name": "midpoint_w2", "estimator": "plain"},
        ]
    )
    s = Scene.model_validate(d)
    assert [o.key for o in s.observe] == ["energy", "energy:zv", "energy[f1]:zv", "midpoint_w2"]
    out = s.to_dict()["observe"]
    # the default estimator is not written: existing scenes serialise as before
    assert out[0] == "energy" and out[3] == "midpoint_w2"
    assert out[1] == {"name": "energy", "estimator": ZV}
    assert Scene.from_yaml(s.to_yaml()) == s
    with pytest.raises(ValueError, match="estimator"):
        Scene.model_validate(filament_scene(observe=[{"name": "energy", "estimator": "zv"}]))


def test_zero_variance_without_a_bath_is_refused():
    scene = loaded_filament(bath=False)
    scene = scene.model_copy(update={"observe": both("energy")})
    model = scene.compile()
    with pytest.raises(ModelError, match=r"observe: energy:zv") as e:
        compile_observables(model, scene.observe)
    msg = str(e.value)
    assert "no bath" in msg and "model.bath" in msg and "estimator: zero-variance" in msg


def test_singular_tangent_is_refused(monkeypatch):
    model = femld.Model.from_spec(frame(kT=1e-2))

    def singular(model, q):
        K = femld.assembly.tangent_stiffness(model, q).tolil()
        K[0, :] = 0.0
        K[:, 0] = 0.0
        return sp.csc_matrix(K)

    monkeypatch.setattr(femld.estimators, "tangent_stiffness", singular)
    with pytest.raises(ModelError, match="singular") as e:
        compile_observables(model, [ObservableSpec(name="shear_force", estimator=ZV)])
    assert "observe: shear_force:zv" in str(e.value) and "supports" in str(e.value)


def test_nonfinite_gradient_is_refused():
    """Non-affinity is NaN at gamma = 0: no gradient, a named error."""
    model = femld.Model.from_spec(frame(kT=1e-2, gamma=0.0))
    with pytest.raises(ModelError, match="observe: nonaffinity:zv.*not finite"):
        compile_observables(model, [ObservableSpec(name="nonaffinity", estimator=ZV)])


def test_validity_warning():
    lin = loaded_filament().compile()
    net = femld.Model.from_spec(frame(kT=1e-2))
    spec = femld.IntegratorSpec

    def integ(model, **kw):
        return femld.api.build_integrator(model, spec(**kw))

    assert zero_variance_valid(lin, integ(lin, type="implicit", dt=1e-4, theta=0.5)) is None
    exact = integ(lin, type="implicit", dt=1e-4, theta=1.0, stationary="exact")
    assert zero_variance_valid(lin, exact) is None
    for model, it in (
        (lin, integ(lin, type="implicit", dt=1e-4, theta=1.0)),
        (lin, integ(lin, type="euler-maruyama", dt=1e-12)),
        (net, integ(net, type="implicit", dt=1e-3, theta=0.5)),
    ):
        w = zero_variance_valid(model, it)
        assert isinstance(w, str) and "\n" not in w and it.name in w
    elem = loaded_filament(noise="element").compile()
    assert zero_variance_valid(elem, integ(elem, type="implicit", dt=1e-4, theta=0.5))

    # the integrators declare it (Integrator.samples_exactly), no name is matched
    mh = integ(net, type="metropolis", dt=1e-3)
    assert mh.samples_exactly() and zero_variance_valid(net, mh) is None
    assert not integ(net, type="implicit", dt=1e-3, theta=0.5).samples_exactly()
