"""Zero-energy mechanisms left by spring crosslinks (Model.floppy_modes): exact counts."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from femld.model import Model, ModelError
from femld.networks import random_network_3d
from femld.scene import Clamp, Filament, Material, ModelSpec, SpringCrosslink

MAT = Material(EI=0.01, EA=10.0)


def _rods(springs, clamp_b=False):
    """Rod ``a`` clamped at its start; rod ``b`` 0.2 above it, joined by central springs at
    the given node pairs (a's node, b's node)."""
    f1 = Filament(id="a", points=[[0, 0], [1, 0]], n_elements=4, material=MAT)
    f2 = Filament(id="b", points=[[0.1, 0.2], [1.1, 0.3]], n_elements=4, material=MAT)
    supports = [Clamp(type="clamp", filament="a", at=0)]
    if clamp_b:
        supports.append(Clamp(type="clamp", filament="b", at=0))
    return ModelSpec(
        filaments=[f1, f2],
        crosslinks=[
            SpringCrosslink(type="spring", nodes=[("a", i), ("b", j)], k=3.0) for i, j in springs
        ],
        supports=supports,
        element_options={"frame": "corotational"},
    )


def _null_dim(K: np.ndarray) -> int:
    """Dimension of the null space of a small dense stiffness (SVD, relative 1e-10)."""
    sv = sla.svdvals(K)
    return int(np.sum(sv < 1e-10 * sv[0]))


@pytest.mark.parametrize(
    ("springs", "expected"),
    [
        ([(1, 1), (3, 3)], 1),  # a rod has 3 rigid motions in 2D; two distances fix two
        ([(1, 1), (3, 3), (4, 2)], 0),  # three non-concurrent springs fix it
        ([(2, 2), (2, 2), (4, 4)], 1),  # the same spring twice is one constraint
    ],
)
def test_2d_rod_held_by_springs_has_three_minus_independent_springs_mechanisms(springs, expected):
    m = Model.from_spec(_rods(springs))
    n, exact, names = m.floppy_modes()
    assert exact and n == expected
    # the stiffness itself has exactly that many zero eigenvalues
    assert _null_dim(m.K.toarray()) == expected
    if expected:
        assert names == ["'b'"]


def test_no_spring_no_mechanism_and_a_clamped_pair_has_none():
    assert Model.from_spec(_rods([(2, 2)], clamp_b=True)).floppy_modes() == (0, True, [])
    welded = random_network_3d(density=40.0, box=1.5, capture_distance=0.06, seed=2)
    assert Model.from_spec(welded).floppy_modes() == (0, True, [])


def test_single_spring_is_refused_or_counted():
    # one central spring leaves rod b two mechanisms (a turn about the spring end and a swing
    # of the spring about a's node); the model compiles only while rounding hides them
    try:
        m = Model.from_spec(_rods([(2, 2)]))
    except ModelError as e:  # an exactly singular factorisation: the compile's own refusal
        assert "mechanism" in str(e)
    else:
        assert m.floppy_modes()[:2] == (2, True)


def test_central_spring_network_count_is_the_maxwell_count():
    """Below the isostatic point every central spring removes one rigid-body freedom: the
    mechanisms number 5 per straight filament (3 translations, 2 rotations: no twist DOF)
    less one per spring, less the 3 translations of the pinned node (no self-stress)."""
    spec = random_network_3d(
        density=40.0, box=1.5, capture_distance=0.06, seed=2, crosslink="spring", k=1e3
    )
    m = Model.from_spec(spec)
    n, exact, names = m.floppy_modes()
    maxwell = 5 * len(m.filaments) - len(spec.crosslinks) - 3
    assert exact and n == maxwell, f"{n} mechanisms against the Maxwell count {maxwell}"
    assert len(names) == 3
    assert any(line.startswith(f"mechanisms: {n} zero-energy") for line in m.summary_lines())


def test_bending_linkers_leave_only_swivels():
    # k_bend > 0: a filament held by one linker still turns about the linker axis
    spec = random_network_3d(
        density=40.0,
        box=1.5,
        capture_distance=0.06,
        seed=2,
        crosslink="spring",
        k=1e3,
        k_bend=1.0,
    )
    m = Model.from_spec(spec)
    n, exact, _ = m.floppy_modes()
    # one swivel per filament that a single linker holds (dangling filaments)
    from collections import Counter

    held = Counter(f for c in spec.crosslinks for f, _ in c.nodes)
    singles = sum(1 for f in spec.filaments if held[f.id] == 1)
    assert exact and n == singles, f"{n} mechanisms, {singles} singly held filaments"
