"""Plugins from outside femld: an element type and an integrator installed through the entry-point
groups ``femld.elements`` and ``femld.integrators`` (a throw-away distribution built in the test)
run from YAML like the built-ins, and are asked for their capabilities through the declared
protocol (ElementBatch capabilities, Integrator.recommended_dt / dt_variants).  One element and
one integrator are written from scratch against the base classes (no built-in behind them), and
a plugin that fails to load is named, with its error, where a scene asks for it."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
import yaml

import femld
from femld import registry
from femld.cli import main as femld_cli

PLUGIN = '''
import numpy as np
from femld.elements.base import ElementBatch
from femld.elements.beam2d import Beam2D
from femld.errors import ModelError
from femld.integrators.base import Integrator, State
from femld.integrators.euler_maruyama import EulerMaruyama


class StiffBeam(Beam2D):
    """beam2d with twice the bending rigidity (a stand-in for a new element type)."""

    name = "stiff-beam2d"

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, 2.0 * np.asarray(EI), EA, options, material)


class ScratchBeam(ElementBatch):
    """Linear planar Euler-Bernoulli beam written against ElementBatch alone: Hermite
    deflection w, linear axial u, every matrix by 4-point Gauss quadrature (exact for the
    degree-6 integrands); local DOFs (u1, w1, th1, u2, w2, th2) with th = dw/dx."""

    name = "scratch-beam2d"
    dimension = 2
    node_dofs = 3
    translation_dofs = (0, 1)
    rotation_dofs = (2,)

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, EI, EA, options, material)
        if EA is not None:
            raise ValueError("scratch-beam2d: the linear path only; drop material.EA")
        t = self.tangent
        self._n = np.stack([-t[:, 1], t[:, 0]], axis=1)
        R = np.zeros((self.n_el, 6, 6))  # global element DOFs -> local
        for o in (0, 3):
            R[:, o, o : o + 2], R[:, o + 1, o : o + 2], R[:, o + 2, o + 2] = t, self._n, 1.0
        self.R = R
        x, wq = np.polynomial.legendre.leggauss(4)
        s, wq, h = 0.5 * (x + 1), 0.5 * wq, self.length[:, None]
        H = np.stack([1 - 3 * s**2 + 2 * s**3 + 0 * h, h * (s - 2 * s**2 + s**3),
                      3 * s**2 - 2 * s**3 + 0 * h, h * (s**3 - s**2)], axis=1)  # fmt: skip
        H2 = np.stack([(12 * s - 6) / h**2, (6 * s - 4) / h, (6 - 12 * s) / h**2,
                       (6 * s - 2) / h], axis=1)  # fmt: skip
        Lu = np.stack([1 - s + 0 * h, s + 0 * h], axis=1)
        hq = h[:, :, None] * wq  # (n_el, 1, n_q)
        self._Kw = self.EI[:, None, None] * np.einsum("eiq,ejq->eij", H2 * hq, H2)
        self._Mw = np.einsum("eiq,ejq->eij", H * hq, H)
        self._Mu = np.einsum("eiq,ejq->eij", Lu * hq, Lu)
        self._lw, self._lu = (H * hq).sum(-1), (Lu * hq).sum(-1)
        self._K = self._glob(Kw=self._Kw)

    _W, _U = np.array([1, 2, 4, 5]), np.array([0, 3])

    def _glob(self, Kw=None, Ku=None):
        Kl = np.zeros((self.n_el, 6, 6))
        if Kw is not None:
            Kl[:, self._W[:, None], self._W] = Kw
        if Ku is not None:
            Kl[:, self._U[:, None], self._U] = Ku
        return np.einsum("eji,ejk,ekl->eil", self.R, Kl, self.R)

    def _vec(self, w=None, u=None):
        fl = np.zeros((self.n_el, 6))
        if w is not None:
            fl[:, self._W] = w
        if u is not None:
            fl[:, self._U] = u
        return np.einsum("eji,ej->ei", self.R, fl)

    def transverse_directions(self):
        return self._n[:, None, :]

    def bending_rotation_directions(self):
        return np.ones((self.n_el, 1, 1))

    def bending_stiffness(self):
        return self._K.copy()

    def axial_stiffness(self):
        return np.zeros((self.n_el, 6, 6))

    def friction(self, xi, xi_axial):
        xa = np.broadcast_to(np.asarray(xi_axial, float), (self.n_el,))[:, None, None]
        return self._glob(Kw=xi * self._Mw, Ku=xa * self._Mu)

    def distributed_load(self, q):
        q = np.broadcast_to(np.asarray(q, float), (self.n_el, 2))
        qt, qn = (q * self.tangent).sum(1), (q * self._n).sum(1)
        return self._vec(w=qn[:, None] * self._lw, u=qt[:, None] * self._lu)

    def uniform_transverse_unit_loads(self):
        return self._vec(w=self._lw)[:, None, :]

    def uniform_axial_unit_loads(self):
        return self._vec(u=self._lu)[:, None, :]

    def energy(self, xe):
        return 0.5 * np.einsum("...ei,eij,...ej->...e", xe, self._K, xe)

    def internal_force(self, xe):
        return np.einsum("eij,...ej->...ei", self._K, xe)

    def tangent_stiffness(self, xe):
        return np.broadcast_to(self._K, xe.shape[:-1] + (6,)).copy()

    def axial_strain(self, xe):
        loc = np.einsum("eij,...ej->...ei", self.R, xe)
        return (loc[..., 3] - loc[..., 0]) / self.length


class ScratchBackwardEuler(Integrator):
    """Backward Euler of the linear path written against the base class alone:
    (C + dt K) q' = C q + dt f + sqrt(2 kT dt) L xi, with C = L L^T (the consistent noise)."""

    name = "scratch-backward-euler"

    def __init__(self, model, dt, **options):
        super().__init__(model, dt, **options)
        if not model.linear:
            raise ModelError("scratch-backward-euler: linear models only")
        C, K = model.C.toarray(), model.K.toarray()
        self._A = np.linalg.inv(C + dt * K)
        self._C = C
        bath = model.bath
        self._L = None if bath is None else np.linalg.cholesky(C) * np.sqrt(2 * bath.kT * dt)

    def step(self, state: State) -> State:
        rhs = state.q @ self._C + self.dt * self.model.f
        if self._L is not None:
            rhs = rhs + state.rng.standard_normal(state.q.shape) @ self._L.T
        state.q = rhs @ self._A.T
        state.t += self.dt
        state.step += 1
        return state


class PluginEM(EulerMaruyama):
    """The explicit step under another name, with its own dt rule."""

    name = "plugin-em"

    @classmethod
    def recommended_dt(cls, model, accuracy=0.01, theta=None, scales=None):
        dt, _ = super().recommended_dt(model, accuracy, theta, scales)
        return 0.5 * dt, "half the explicit rule (plugin)"
'''

ENTRY_POINTS = """
[femld.elements]
stiff-beam2d = femld_plugin_demo:StiffBeam
scratch-beam2d = femld_plugin_demo:ScratchBeam

[femld.integrators]
plugin-em = femld_plugin_demo:PluginEM
scratch-backward-euler = femld_plugin_demo:ScratchBackwardEuler
broken-integrator = femld_plugin_demo:NoSuchClass
"""


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    site = tmp_path / "site"
    (site / "femld_plugin_demo").mkdir(parents=True)
    (site / "femld_plugin_demo" / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    dist = site / "femld_plugin_demo-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: femld-plugin-demo\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(site))
    for reg in (registry.elements, registry.integrators):
        # rescan the entry points; the registries (built-ins loaded first) are restored
        # afterwards
        reg.names()
        monkeypatch.setattr(reg, "_entries", dict(reg._entries))
        monkeypatch.setattr(reg, "_loaded", False)
    return site


def _scene(element, integrator, tmp_path, bath=True):
    d = {
        "model": {
            "element": element,
            "filaments": [
                {
                    "id": "f1",
                    "points": [[0.0, 0.0], [1.0, 0.0]],
                    "n_elements": 6,
                    "material": {"EI": 100.0},
                }
            ],
            "supports": [
                {"type": "hinge", "filament": "f1", "at": "start"},
                {"type": "hinge", "filament": "f1", "at": "end"},
            ],
            "loads": [{"type": "distributed", "filament": "f1", "q": [0.0, -1.0]}],
        },
        "integrator": {"type": integrator, "dt": 1e-9},
        "run": {"t_end": 2e-7, "ensemble": 4, "seed": 3, "sample_every": 10},
        "observe": [{"name": "midpoint_deflection", "filament": "f1"}],
    }
    if bath:
        d["model"]["bath"] = {"kT": 1.0, "xi": 1.0, "noise": "consistent"}
    p = tmp_path / f"{element}-{integrator}-{bath}.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def test_outside_element_and_integrator_run_from_yaml(plugin, tmp_path):
    assert "stiff-beam2d" in registry.elements.names()
    assert "plugin-em" in registry.integrators.names()
    # the outside element, statically: twice the rigidity halves the deflection
    out = {}
    for element in ("beam2d", "stiff-beam2d"):
        path = _scene(element, "euler-maruyama", tmp_path, bath=False)
        assert femld_cli(["solve", str(path), "--out", str(tmp_path / element), "--quiet"]) == 0
        s = json.loads((tmp_path / element / "summary.json").read_text())
        out[element] = s["observables"]["midpoint_deflection[f1]"]["mean"]
    np.testing.assert_allclose(out["stiff-beam2d"], 0.5 * out["beam2d"], rtol=1e-10)
    # the outside integrator, thermally: the same stream as the built-in it extends
    runs = {}
    for integ in ("euler-maruyama", "plugin-em"):
        path = _scene("stiff-beam2d", integ, tmp_path)
        assert femld_cli(["run", str(path), "--out", str(tmp_path / integ), "--quiet"]) == 0
        runs[integ] = json.loads((tmp_path / integ / "summary.json").read_text())
    assert runs["plugin-em"]["integrator"] == "plugin-em"
    assert runs["plugin-em"]["observables"] == runs["euler-maruyama"]["observables"]


def test_outside_integrator_owns_its_dt_rule(plugin, tmp_path):
    """`femld validate` and `--dt auto` ask the integrator class, not a list of names."""
    sc = femld.Scene.from_yaml(_scene("stiff-beam2d", "plugin-em", tmp_path))
    model = sc.compile()
    from femld.timestep import recommend_dt

    dt_em, _ = recommend_dt(model, "euler-maruyama")
    dt_pl, rule = recommend_dt(model, "plugin-em")
    assert dt_pl == pytest.approx(0.5 * dt_em) and "plugin" in rule
    lines = femld.api.validate_scene(sc)
    assert any(line.startswith("recommended dt for 1 % accuracy, plugin-em:") for line in lines)
    assert femld.api.auto_dt(sc, model).integrator.dt == pytest.approx(dt_pl)


def test_element_capabilities_are_declared_by_the_base_class():
    """What the model and the solvers ask an element for has a default on ElementBatch."""
    from femld.elements.base import ElementBatch

    for name in ("quadratic_strain", "membrane", "material_fields", "tangent_stiffness_columns"):
        assert hasattr(ElementBatch, name), name
    tb = registry.elements.get("beam2d-twistbend")
    assert tb.material_fields == ("GJ", "twist_bend")


def test_integrator_written_from_scratch_runs_from_yaml_to_the_static_solution(plugin, tmp_path):
    """No built-in behind it: 200 backward-Euler steps of 20 tau_1 in all relax the loaded
    filament to the static deflection (error ~ exp(-20) of it)."""
    path = _scene("beam2d", "scratch-backward-euler", tmp_path, bath=False)
    d = yaml.safe_load(path.read_text())
    model = femld.Scene.model_validate(d).compile()
    from femld.timestep import time_scales

    tau = time_scales(model).tau_1
    d["integrator"]["dt"] = 0.1 * tau
    d["run"] = {"t_end": 20 * tau, "burn_in": 19 * tau, "ensemble": 2, "sample_every": 200}
    path.write_text(yaml.safe_dump(d))
    assert femld_cli(["run", str(path), "--out", str(tmp_path / "scratch"), "--quiet"]) == 0
    ran = json.loads((tmp_path / "scratch" / "summary.json").read_text())
    assert femld_cli(["solve", str(path), "--out", str(tmp_path / "static"), "--quiet"]) == 0
    static = json.loads((tmp_path / "static" / "summary.json").read_text())
    key = "midpoint_deflection[f1]"
    assert ran["integrator"] == "scratch-backward-euler"
    w, w0 = ran["observables"][key]["mean"], static["observables"][key]["mean"]
    assert abs(w - w0) < 1e-6 * abs(w0), (w, w0)


def test_element_written_from_scratch_is_exact_statically_and_thermally(plugin, tmp_path):
    """No built-in behind it either: the ScratchBeam (its own Hermite matrices by quadrature)
    solves the hinged beam under a uniform load to the closed form 5 q L^4 / (384 EI) (Hermite
    cubics are nodally exact), and a thermal run from YAML through the CLI gives the built-in
    beam2d's numbers (the same matrices, so the same trajectory to rounding)."""
    assert "scratch-beam2d" in registry.elements.names()
    path = _scene("scratch-beam2d", "euler-maruyama", tmp_path, bath=False)
    assert femld_cli(["solve", str(path), "--out", str(tmp_path / "s"), "--quiet"]) == 0
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    w = s["observables"]["midpoint_deflection[f1]"]["mean"]
    exact = -5 * 1.0 * 1.0**4 / (384 * 100.0)  # q = -1, L = 1, EI = 100
    assert abs(w - exact) < 1e-12, (w, exact)
    runs = {}
    for element in ("beam2d", "scratch-beam2d"):
        path = _scene(element, "euler-maruyama", tmp_path)
        assert femld_cli(["run", str(path), "--out", str(tmp_path / element), "--quiet"]) == 0
        runs[element] = json.loads((tmp_path / element / "summary.json").read_text())
    key = "midpoint_deflection[f1]"
    a, b = (runs[e]["observables"][key] for e in ("beam2d", "scratch-beam2d"))
    assert runs["scratch-beam2d"]["element"] == "scratch-beam2d"
    np.testing.assert_allclose(b["mean"], a["mean"], rtol=1e-9)
    np.testing.assert_allclose(b["sem"], a["sem"], rtol=1e-6)


def test_a_plugin_that_fails_to_load_is_named_with_its_error(plugin, tmp_path, capsys):
    path = _scene("beam2d", "broken-integrator", tmp_path)
    assert femld_cli(["run", str(path), "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "'broken-integrator' is installed as a plugin" in err
    assert "femld_plugin_demo:NoSuchClass: AttributeError" in err
    assert "Traceback" not in err
    assert "broken-integrator" in registry.integrators.failed
    with pytest.raises(registry.UnknownNameError, match="plugins that failed to load"):
        registry.integrators.get("no-such-name")
