"""Closed forms of :mod:`femld.theory.semiflexible`: the Gittes--MacKintosh asymptote, its
phase, the periodic mode sum it is the limit of, and the stored length."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from femld.theory.semiflexible import (
    gittes_mackintosh_modulus,
    longitudinal_compliance,
    periodic_filament_modulus,
    stored_length,
)


def test_gittes_mackintosh_3d_isotropic_form_and_phase():
    """(1/15) rho kappa l_p (2 i omega zeta / kappa)^{3/4}: exponent 3/4, phase 3 pi / 8."""
    w = np.array([1.0, 10.0, 1e4])
    G = gittes_mackintosh_modulus(w, rho=2.0, kappa=3.0, kT=0.5, zeta=1.5, dimension=3)
    ref = 2.0 * 3.0 * (3.0 / 0.5) / 15 * (2 * 1.5 * w / 3.0) ** 0.75
    assert np.allclose(np.abs(G), ref, rtol=1e-13)
    assert np.allclose(np.angle(G), 3 * math.pi / 8, rtol=1e-13)
    # one polarization in 2D: 1 / alpha twice as large, isotropic in-plane average 1/8
    G2 = gittes_mackintosh_modulus(w, 2.0, 3.0, 0.5, 1.5, dimension=2)
    assert np.allclose(np.abs(G2) / ref, 2 * 15 / 8, rtol=1e-13)


@pytest.mark.parametrize("dimension", [2, 3])
def test_periodic_mode_sum_tends_to_the_asymptote(dimension):
    """The tension-free mode sum over q = 2 pi k / ell (k != 0) is the integral of the
    asymptote less the missing k = 0 term: 1/alpha -> GM with a relative error ~ 2.8 / (q ell)
    (q = (omega zeta / 2 kappa)^{1/4}), fitted here as a log-log slope of -1 +- 0.05."""
    kappa, kT, zeta, ell = 1.0, 0.25, 1.0, 1.0
    q = np.array([50.0, 100.0, 200.0, 400.0])
    w = 2 * kappa * q**4 / zeta
    inv_alpha = 1 / longitudinal_compliance(w, ell, kappa, kT, zeta, 0.0, dimension, 400_000)
    gm = gittes_mackintosh_modulus(w, 1.0, kappa, kT, zeta, dimension, orientation=1.0)
    err = np.abs(inv_alpha / gm - 1)
    assert np.all(err < 3.5 / (q * ell)) and err[-1] < 0.01, err
    slope = np.polyfit(np.log(q), np.log(err), 1)[0]
    assert abs(slope + 1) < 0.05, slope
    assert np.all(np.abs(np.angle(inv_alpha) - 3 * math.pi / 8) < 2 / (q * ell))


@settings(max_examples=25, deadline=None)
@given(
    tension=st.floats(0.0, 1e4),
    ell=st.floats(0.2, 5.0),
    kT=st.floats(1e-3, 10.0),
)
def test_stored_length_closed_form_matches_the_mode_sum(tension, ell, kT):
    kappa = 1.3
    k = np.arange(1, 2_000_001, dtype=float)
    q = 2 * math.pi * k / ell
    # k and -k, d = 2; the tail beyond K ~ ell^2 / (4 pi^2 kappa K) (Euler-Maclaurin)
    K = k[-1]
    tail = ell**2 / (4 * math.pi**2 * kappa) * (1 / K - 1 / (2 * K**2))
    direct = 2 * (kT / (2 * ell)) * (np.sum(1.0 / (kappa * q**2 + tension)) + tail)
    assert abs(stored_length(ell, kappa, kT, tension, 2) / direct - 1) < 1e-8


def test_periodic_filament_modulus_series_and_projection():
    """G* = (R/V) (n_x n_y)^2 / ((ell/R) alpha + 1/EA): reduces to rho (n_x n_y)^2 / alpha
    for R = ell and EA = inf; a finite EA adds its compliance in series."""
    w = np.array([1e6, 1e7])
    kw = dict(length=1.0, volume=0.5, nxny=0.5, kappa=1.0, kT=1.0, zeta=1.0, dimension=2)
    G = periodic_filament_modulus(w, projected=1.0, **kw)
    alpha = longitudinal_compliance(w, 1.0, 1.0, 1.0, 1.0, 0.0, 2)
    assert np.allclose(G, 2.0 * 0.25 / alpha, rtol=1e-13)
    Ge = periodic_filament_modulus(w, projected=1.0, EA=1e5, **kw)
    assert np.allclose(1 / Ge, 1 / G + 1 / (2.0 * 0.25 * 1e5), rtol=1e-12)
