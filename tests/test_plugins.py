"""Plugins from outside femld: an element type and an integrator installed through the entry-point
groups ``femld.elements`` and ``femld.integrators`` (a throw-away distribution built in the test)
run from YAML like the built-ins, and are asked for their capabilities through the declared
protocol (ElementBatch capabilities, Integrator.recommended_dt / dt_variants)."""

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
from femld.elements.beam2d import Beam2D
from femld.integrators.euler_maruyama import EulerMaruyama


class StiffBeam(Beam2D):
    """beam2d with twice the bending rigidity (a stand-in for a new element type)."""

    name = "stiff-beam2d"

    def __init__(self, X1, X2, EI, EA, options=None, material=None):
        super().__init__(X1, X2, 2.0 * np.asarray(EI), EA, options, material)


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

[femld.integrators]
plugin-em = femld_plugin_demo:PluginEM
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
