"""Rigid crosslinks: welded nodes share every DOF; junction patch tests."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

import femld

EI, EA, L = 2.0, 1e3, 1.0


def cross(load=(0.0, -1e-4), supports="hinge", bath=False, n=4):
    """Two filaments crossing at their midpoints, welded there; ends supported."""
    d = {
        "model": {
            "filaments": [
                {
                    "id": "h",
                    "points": [[0, 0.5], [1, 0.5]],
                    "n_elements": n,
                    "material": {"EI": EI, "EA": EA},
                },
                {
                    "id": "v",
                    "points": [[0.5, 0], [0.5, 1]],
                    "n_elements": n,
                    "material": {"EI": EI, "EA": EA},
                },
            ],
            "crosslinks": [{"type": "rigid", "nodes": [["h", n // 2], ["v", n // 2]]}],
            "supports": []
            if supports is None
            else [
                {"type": supports, "filament": f, "at": at} for f in "hv" for at in ("start", "end")
            ],
            "loads": [{"type": "point", "filament": "h", "at": n // 2, "force": list(load)}],
        },
        "observe": [
            {"name": "midpoint_deflection", "filament": "h"},
            {"name": "axial_force", "filament": "v"},
        ],
    }
    if bath:
        d["model"]["bath"] = {"kT": 1.0, "xi": 1.0, "noise": "consistent"}
    return femld.Scene.model_validate(d)


def test_welded_node_is_shared():
    m = cross().compile()
    assert len(m.X) == 2 * 5 - 1
    h, v = m.filaments
    assert h.nodes[2] == v.nodes[2]
    assert "rigid crosslinks (1)" in m.terms
    assert len(m.fast_axial) == 4  # interior non-junction nodes, one axial direction each


def test_crossed_beams_share_a_point_load_by_stiffness():
    """Load transverse to h is axial for v: w = P / (48 EI / L^3 + 4 EA / L)."""
    P = 1e-4
    sc = cross(load=(0.0, -P))
    m = sc.compile()
    q, summary = femld.solve_scene(sc, model=m)
    w = summary["observables"]["midpoint_deflection[h]"]["mean"]
    k = 48 * EI / L**3 + 4 * EA / L
    assert w == pytest.approx(-P / k, rel=1e-6)
    # v carries most of it axially: compression in its lower half, tension above
    x = m.full(q[None])[0]
    assert abs(x[m.filaments[1].nodes[2] * 3 + 1] - w) < 1e-15


def test_free_network_names_its_rigid_modes():
    with pytest.raises(femld.ModelError) as e:
        cross(supports=None).compile()
    msg = str(e.value)
    assert "3 free rigid-body mode" in msg and "filaments 'h', 'v'" in msg
    assert "rotation about point (0.5, 0.5)" in msg


def test_rigid_rotation_of_the_network_costs_no_energy(monkeypatch):
    from femld.model import Model

    monkeypatch.setattr(Model, "check_constrained", lambda self: None)
    model = cross(supports=None, load=(0.0, 0.0)).compile()
    phi, c = 1e-6, np.array([0.5, 0.5])
    r = model.X - c
    x = np.zeros(model.n_full)
    x[0::3], x[1::3], x[2::3] = -phi * r[:, 1], phi * r[:, 0], phi
    U = model.elements.energy(model.element_dofs(x[None]))
    # exactly zero for the linear part; the fixed-frame von Karman strain pays O(phi^4)
    assert np.abs(U).max() < EA * L * phi**4


def test_thermal_network_runs_with_both_integrators():
    sc = cross(bath=True, load=(0.0, 0.0))
    for spec in ({"type": "euler-maruyama", "dt": 1e-7}, {"type": "implicit", "dt": 1e-4}):
        d = sc.to_dict()
        d["integrator"] = spec
        d["run"] = {"t_end": 200 * spec["dt"], "ensemble": 4, "sample_every": 20}
        res = femld.run_scene(femld.Scene.model_validate(d))
        assert np.all(np.isfinite(res.state.q))


def test_bad_crosslinks_are_rejected():
    d = cross().to_dict()
    d["model"]["crosslinks"][0]["nodes"][1] = ["zz", 2]
    with pytest.raises(ValidationError, match="unknown filament 'zz'"):
        femld.Scene.model_validate(d)
    d = cross().to_dict()
    d["model"]["crosslinks"][0]["nodes"][1] = ["v", 9]
    with pytest.raises(ValidationError, match="nodes 0..4"):
        femld.Scene.model_validate(d)
    d = cross().to_dict()
    d["model"]["crosslinks"][0]["nodes"][1] = ["v", 1]
    with pytest.raises(femld.ModelError, match="different positions"):
        femld.Scene.model_validate(d).compile()
    d = cross().to_dict()
    for f in d["model"]["filaments"]:
        del f["material"]["EA"]
    with pytest.raises(femld.ModelError, match="needs material.EA"):
        femld.Scene.model_validate(d).compile()
