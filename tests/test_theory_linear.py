"""Exact linear theory: Lyapunov solutions, mode sum and continuum Green's functions."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import filament_scene

import femld
from femld.theory.linear import (
    continuum_w2,
    em_stationary_covariance,
    midpoint_w2_exact,
    mode_sum_w2,
    stationary_covariance,
)


def model_of(**kw):
    return femld.Scene.model_validate(filament_scene(**kw)).compile()


def test_consistent_noise_gives_kT_K_inverse():
    m = model_of(n=6, noise="consistent")
    S = stationary_covariance(m)
    assert np.allclose(S, np.linalg.inv(m.K.toarray()), rtol=1e-9)


def test_mode_sum_equals_closed_form():
    assert mode_sum_w2(0.5, 1.0, 100.0, 1.0) == pytest.approx(1 / 4800, rel=1e-12)
    assert mode_sum_w2(0.3, 2.0, 7.0, 0.5) == pytest.approx(
        continuum_w2("hinged-hinged", 0.3, 2.0, 7.0, 0.5), rel=1e-12
    )


@pytest.mark.parametrize(
    "bcs,name",
    [
        (("hinge", "hinge"), "hinged-hinged"),
        (("clamp", "clamp"), "clamped-clamped"),
        (("clamp", None), "clamped-free"),
        (("clamp", "hinge"), "clamped-hinged"),
    ],
)
def test_consistent_fem_variance_is_nodally_exact(bcs, name):
    for n in (2, 4, 6):
        m = model_of(n=n, bcs=bcs, noise="consistent")
        val = midpoint_w2_exact(m, stationary_covariance(m))
        x = m.X[m.filaments[0].nodes[m.filaments[0].mid_index], 0]
        assert val == pytest.approx(continuum_w2(name, x, 1.0, 100.0, 1.0), rel=1e-9)


def test_element_noise_converges_to_continuum_with_rate_two():
    ns = np.array([4, 8, 16, 32])
    err = []
    for n in ns:
        m = model_of(n=int(n))
        err.append(abs(midpoint_w2_exact(m, stationary_covariance(m)) / (1 / 4800) - 1))
    slope = np.polyfit(np.log(ns), np.log(err), 1)[0]
    assert slope == pytest.approx(-2.0, abs=0.15), f"element-noise bias rate {slope:.2f}"


def test_em_discrete_covariance_tends_to_continuous_as_dt_to_zero():
    m = model_of(n=4)
    S = stationary_covariance(m)
    diffs = []
    for dt in (1e-8, 1e-9):
        diffs.append(np.abs(em_stationary_covariance(m, dt) - S).max() / np.abs(S).max())
    assert diffs[1] < diffs[0] / 5
