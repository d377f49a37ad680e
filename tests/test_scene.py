"""Scene contract: the documented YAML loads, round-trips, and bad scenes are rejected."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError
from scenes import filament_scene

import femld
from femld.model import ModelError

CONTRACT = """
model:
  dimension: 2
  element: beam2d                 # registry name of the element type
  bath: {kT: 1.0, xi: 1.0, xi_axial: 0.0, noise: element}   # noise: element (Eq. 8) | consistent
  filaments:
    - id: f1
      points: [[0.0, 0.0], [1.0, 0.0]]     # undeformed centreline polyline (2 or more points)
      n_elements: 10
      material: {EI: 100.0}                # EA absent: inextensible small-deflection (linear) path
  supports:
    - {type: hinge, filament: f1, at: start}   # at: start | end | integer node index
    - {type: hinge, filament: f1, at: end}     # hinge: displacement fixed, rotation free
                                              # clamp: displacement and rotation fixed
  loads:
    - {type: distributed, filament: f1, q: [0.0, -1.0]}     # force per unit length, global frame
    - {type: point, filament: f1, at: 5, force: [0.0, -0.1]}  # force on one node, global frame
integrator: {type: euler-maruyama, dt: 4.0e-10}
run: {t_end: 5.0e-4, burn_in: 1.0e-4, sample_every: 50, ensemble: 64, seed: 1}
observe: [midpoint_w2]
"""


def test_contract_scene_loads_and_compiles():
    s = femld.Scene.from_yaml(CONTRACT)
    m = s.compile()
    assert m.n_elements == 10 and m.n_red == 20
    assert s.model.bath.noise == "element" and s.integrator.dt == 4e-10
    assert [o.key for o in s.observe] == ["midpoint_w2"]
    assert femld.Scene.from_yaml(s.to_yaml()) == s


def test_python_api_builds_the_same_scene():
    s = femld.Scene(
        model=femld.ModelSpec(
            bath=femld.ThermalBath(kT=1.0, xi=1.0),
            filaments=[
                femld.Filament(
                    id="f1", points=[[0, 0], [1, 0]], n_elements=10, material=femld.Material(EI=100)
                )
            ],
            supports=[
                femld.Hinge(type="hinge", filament="f1", at="start"),
                femld.Hinge(type="hinge", filament="f1", at="end"),
            ],
            loads=[
                femld.DistributedLoad(type="distributed", filament="f1", q=[0.0, -1.0]),
                femld.PointLoad(type="point", filament="f1", at=5, force=[0.0, -0.1]),
            ],
        ),
        integrator=femld.IntegratorSpec(type="euler-maruyama", dt=4e-10),
        run=femld.RunSpec(t_end=5e-4, burn_in=1e-4, sample_every=50, ensemble=64, seed=1),
        observe=["midpoint_w2"],
    )
    assert s == femld.Scene.from_yaml(CONTRACT)


support_types = st.sampled_from(["hinge", "clamp", None])


@given(
    n=st.integers(1, 30),
    EI=st.floats(1e-3, 1e4),
    noise=st.sampled_from(["element", "consistent"]),
    bcs=st.tuples(st.sampled_from(["hinge", "clamp"]), support_types),
    seed=st.integers(0, 2**31),
    ens=st.integers(1, 100),
    obs=st.lists(st.sampled_from(["midpoint_w2", "midpoint_deflection", "energy"]), max_size=3),
)
def test_scene_round_trips_through_yaml(n, EI, noise, bcs, seed, ens, obs):
    d = filament_scene(
        n=n, EI=EI, noise=noise, bcs=bcs, dt=1e-9, seed=seed, ensemble=ens, observe=obs
    )
    s = femld.Scene.model_validate(d)
    assert femld.Scene.from_yaml(s.to_yaml()) == s
    assert femld.Scene.model_validate_json(s.to_json()) == s


def bad(mutate):
    d = filament_scene(dt=1e-9)
    mutate(d)
    return d


BAD = {
    "EI <= 0": (lambda d: d["model"]["filaments"][0]["material"].update(EI=-1), "EI"),
    "kT <= 0": (lambda d: d["model"]["bath"].update(kT=0), "kT"),
    "xi <= 0": (lambda d: d["model"]["bath"].update(xi=-2), "xi"),
    "n_elements <= 0": (lambda d: d["model"]["filaments"][0].update(n_elements=0), "n_elements"),
    "one point": (lambda d: d["model"]["filaments"][0].update(points=[[0, 0]]), "two points"),
    "zero-length segment": (
        lambda d: d["model"]["filaments"][0].update(points=[[0, 0], [0, 0], [1, 0]]),
        "zero length",
    ),
    "unknown filament": (
        lambda d: d["model"]["supports"].append({"type": "hinge", "filament": "zz", "at": 1}),
        "unknown filament 'zz'",
    ),
    "unknown node": (
        lambda d: d["model"]["supports"].append({"type": "hinge", "filament": "f1", "at": 99}),
        "nodes 0..10",
    ),
    "unknown element": (lambda d: d["model"].update(element="beam9"), "known element types"),
    "unknown integrator": (lambda d: d["integrator"].update(type="rk99"), "known integrators"),
    "unknown observable": (lambda d: d.update(observe=["nope"]), "known observables"),
    "3D points in 2D": (
        lambda d: d["model"]["filaments"][0].update(points=[[0, 0, 0], [1, 0, 0]]),
        "3D points",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scene_rejected_at_construction(case):
    mutate, needle = BAD[case]
    with pytest.raises(ValidationError) as e:
        femld.Scene.model_validate(bad(mutate))
    assert needle in str(e.value), str(e.value)


def test_rigid_body_modes_are_named():
    d = filament_scene(bcs=("hinge", None))
    with pytest.raises(ModelError, match=r"rotation about point \(0, 0\)"):
        femld.Scene.model_validate(d).compile()
    d = filament_scene(bcs=(None, None))
    with pytest.raises(ModelError) as e:
        femld.Scene.model_validate(d).compile()
    msg = str(e.value)
    assert "2 free rigid-body mode" in msg and "translation along (0, 1)" in msg, msg
    assert "rotation about point (0.5, 0)" in msg, msg


def test_dt_above_limit_names_the_limit():
    from femld.api import build_integrator
    from femld.integrators.base import StabilityError

    s = femld.Scene.model_validate(filament_scene(dt=1e-9))
    with pytest.raises(StabilityError, match=r"limit 2/lambda_max\(C\^-1 K\) = 7.93651e-10"):
        build_integrator(s.compile(), s.integrator)
    s = femld.Scene.model_validate(filament_scene(dt=7.9e-10))
    assert build_integrator(s.compile(), s.integrator).stability_limit() > 7.9e-10


def test_kinked_filament_without_EA_rejected():
    d = filament_scene(points=((0, 0), (0.5, 0.2), (1, 0)))
    with pytest.raises(ModelError, match="kinked"):
        femld.Scene.model_validate(d).compile()
