"""Thermal buckling statistics against the exact discrete mode-sum theory (marker validate).

Each run: n = 4 hinged extensible filament (EI/(kT L) = 100, EA L/kT = 1e6), consistent noise,
64 independent members; tolerance three standard errors of the ensemble mean, SE bound asserted.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import femld
from femld.theory.buckling import discrete_axial_force, hinged_beam_matrices

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from fig4_buckling import EA, EI, EPS_C, F_C, KT, TAU1, L, buckling_scene, explicit_dt  # noqa: E402

pytestmark = pytest.mark.validate
N = 4
KB, GEO = hinged_beam_matrices(N, L, EI)


def run(ratio, dim, xi_axial=0.0, t_end=20 * TAU1, frac=0.15, seed=1):
    d = buckling_scene(ratio, dim, N, "consistent", 1.0, t_end, 4 * TAU1, 64, seed, xi_axial)
    d["integrator"]["dt"] = explicit_dt(d, frac)
    return femld.run_scene(femld.Scene.model_validate(d)).summary["observables"]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("ratio", [0.0, 3.0])
def test_mean_axial_force_matches_discrete_theory(dim, ratio):
    o = run(ratio, dim, seed=10 * dim + int(ratio))["axial_force"]
    th = discrete_axial_force(ratio * EPS_C, KB, GEO, EA, L, KT, dim=dim)
    m, s = o["mean"], o["sem"]
    assert s < 0.05 * F_C, f"standard error {s / F_C:.3f} F_c0 above the 0.05 F_c0 budget"
    assert abs(m - th) < 3 * s, (
        f"{dim}D eps/eps_c0 = {ratio}: <F>/F_c0 = {m / F_C:.4f} +/- {s / F_C:.4f} vs discrete "
        f"theory {th / F_C:.4f}: {abs(m - th) / s:.2f} standard errors (limit 3)"
    )


@pytest.mark.parametrize("xi_ratio", [0.2, 0.5, 1.0])
def test_finite_axial_drag_leaves_equilibrium_unchanged(xi_ratio):
    fast = run(0.0, 2, seed=3, t_end=12 * TAU1)
    slow = run(0.0, 2, xi_axial=xi_ratio, seed=4, t_end=12 * TAU1, frac=0.4)
    th = discrete_axial_force(0.0, KB, GEO, EA, L, KT, dim=2)
    for key in ("axial_force", "midpoint_w2"):
        a, b = fast[key], slow[key]
        se = np.hypot(a["sem"], b["sem"])
        assert abs(a["mean"] - b["mean"]) < 3 * se, (
            f"{key}: fast-axial {a['mean']:.5g} vs xi_ax/xi = {xi_ratio}: {b['mean']:.5g} "
            f"differ by {abs(a['mean'] - b['mean']) / se:.2f} combined standard errors (limit 3)"
        )
    F = slow["axial_force"]
    assert abs(F["mean"] - th) < 3 * F["sem"], (
        f"<F> with xi_ax/xi = {xi_ratio}: {F['mean'] / F_C:.4f} vs theory {th / F_C:.4f}"
    )
