"""Junction patch tests with closed-form answers: a welded "+" and the triangle of Fig. A3b."""

from __future__ import annotations

import numpy as np
import pytest

import femld
from femld.scene import Filament, Hinge, Material, ModelSpec, PointLoad, RigidCrosslink

EI, EA = 2.0, 5e2


def _linear_solution(model):
    """Exact linear response ``K q = f`` at the stress-free reference state."""
    return np.linalg.solve(model.K.toarray(), model.f)


def _node(model, point):
    return int(np.argmin(np.linalg.norm(model.X - np.asarray(point), axis=1)))


@pytest.mark.parametrize("h", [0.5, 0.125])
def test_welded_plus_under_a_junction_load(h):
    """Four clamped arms of length L/2 meeting at a rigid joint, load P along one filament.

    By symmetry the joint does not rotate: the two arms along P act as axial springs
    ``EA / (L/2)``, the two across it as clamped-guided beams ``12 EI / (L/2)^3``, so
    ``delta = P / (4 EA / L + 192 EI / L^3)`` on any mesh with a node at the joint.
    """
    L, P = 1.0, 1e-3
    mat = Material(EI=EI, EA=EA)
    fil = [
        Filament(id="h", points=[[0, 0.5], [0.5, 0.5], [1, 0.5]], element_size=h, material=mat),
        Filament(id="v", points=[[0.5, 0], [0.5, 0.5], [0.5, 1]], element_size=h, material=mat),
    ]
    jh, jv = fil[0].vertex_nodes()[1], fil[1].vertex_nodes()[1]
    spec = ModelSpec(
        filaments=fil,
        crosslinks=[RigidCrosslink(type="rigid", nodes=[("h", jh), ("v", jv)])],
        supports=[
            femld.Clamp(type="clamp", filament=f, at=at) for f in "hv" for at in ("start", "end")
        ],
        loads=[PointLoad(type="point", filament="v", at=jv, force=[0.0, -P])],
    )
    model = femld.Model.from_spec(spec)
    x = model.full(_linear_solution(model)[None])[0]
    j = _node(model, (0.5, 0.5))
    nd = model.node_dofs
    expected = P / (4 * EA / L + 192 * EI / L**3)
    assert x[j * nd + 1] == pytest.approx(-expected, rel=1e-10)
    assert abs(x[j * nd]) < 1e-12 and abs(x[j * nd + 2]) < 1e-12


def _triangle(overhangs, P=1e-3, h=0.125):
    """Equilateral triangle of side 1 made by three filaments of different lengths (Fig. A3b):
    each filament runs along one side and overhangs the corners by the given lengths; corners
    welded and hinged (displacement fixed, rotation free)."""
    A, B, C = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.5, np.sqrt(3) / 2])
    mat = Material(EI=EI, EA=EA)
    fils = []
    for k, (p, q) in enumerate(((A, B), (B, C), (C, A))):
        t = (q - p) / np.linalg.norm(q - p)
        a, b = overhangs[k]
        pts = [p - a * t, p, 0.5 * (p + q), q, q + b * t]
        fils.append(
            Filament(id=f"s{k}", points=[list(v) for v in pts], element_size=h, material=mat)
        )
    vn = [f.vertex_nodes() for f in fils]
    # corner A: start of s0 and end of s2; B: end of s0 and start of s1; C: end of s1, start of s2
    corners = [(("s0", vn[0][1]), ("s2", vn[2][3])), (("s0", vn[0][3]), ("s1", vn[1][1]))]
    corners.append((("s1", vn[1][3]), ("s2", vn[2][1])))
    xl = [RigidCrosslink(type="rigid", nodes=list(c)) for c in corners]
    sup = [Hinge(type="hinge", filament=c[0][0], at=c[0][1]) for c in corners]
    loads = [PointLoad(type="point", filament="s0", at=vn[0][2], force=[0.0, -P])]
    spec = ModelSpec(filaments=fils, crosslinks=xl, supports=sup, loads=loads)
    return femld.Model.from_spec(spec), (A, B, C)


@pytest.mark.parametrize("overhangs", [((0.3, 0.2), (0.5, 0.1), (0.25, 0.6)), ((0.1,) * 2,) * 3])
def test_triangle_midside_load_matches_slope_deflection(overhangs):
    """Mid-side point load on a pinned equilateral triangle with rigid corners.

    Slope-deflection: the loaded side's end rotations are ``-+P a^2 / (48 EI)`` (the unloaded
    sides resist with ``6 EI / a`` each), so ``delta = P a^3/(192 EI) + P a^3/(192 EI) =
    P a^3 / (96 EI)``, independent of the overhangs and of EA (no side changes length).
    """
    P = 1e-3
    model, (A, B, C) = _triangle(overhangs, P)
    x = model.full(_linear_solution(model)[None])[0]
    m = _node(model, 0.5 * (A + B))
    assert x[m * model.node_dofs + 1] == pytest.approx(-P / (96 * EI), rel=1e-10)
    rB = x[_node(model, B) * model.node_dofs + 2]
    assert rB == pytest.approx(P / (48 * EI), rel=1e-10)


def test_triangle_sides_fluctuate_alike_whatever_the_filament_lengths():
    """The paper's point about Fig. A3b: with corners pinned, the three mid-side segments are
    equivalent by symmetry, so their equilibrium variance ``kT [K^-1]`` must be equal even
    though the filaments have different lengths (drag and noise are per element)."""
    model, (A, B, C) = _triangle(((0.3, 0.2), (0.5, 0.1), (0.25, 0.6)))
    Kinv = np.linalg.inv(model.K.toarray())
    P = model.P.toarray()
    nd = model.node_dofs
    variances = []
    for p, q in ((A, B), (B, C), (C, A)):
        t = (q - p) / np.linalg.norm(q - p)
        n = np.array([-t[1], t[0]])
        row = np.zeros(model.n_full)
        k = _node(model, 0.5 * (p + q))
        row[k * nd : k * nd + 2] = n
        v = row @ P
        variances.append(v @ Kinv @ v)
    assert np.ptp(variances) < 1e-10 * max(variances)
    assert variances[0] == pytest.approx(1 / (96 * EI), rel=1e-10)
