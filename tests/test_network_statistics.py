"""Thermal vs athermal shear stress of the paper-size network (marker ``validate``).

The network of Fig. 5 with the L = 120 nm material (EI/(kT L) = 100, EA L/kT = 1e6) run with
:func:`femld.networks.paper.paper_scene`: the ``metropolis`` integrator at the paper's step,
which samples the Boltzmann distribution exactly, so the sweep reports the plain thermal
average ``tau`` and its zero-variance estimate ``tau_zv`` (same mean, a standard error about
two orders of magnitude smaller).  Plain and zero-variance estimates agree within 3 combined
standard errors at both strains.

Small strain (gamma = 2e-4, regime I): the thermal stress differs from the athermal static
value by more than 3 zero-variance standard errors (measured about 5: the thermal stress is
about half the athermal one); the plain average of a paper-length run cannot resolve that.
Large strain (gamma = 5 %, tau/G0 = 0.035, the bending regime II): the elastic stress dwarfs
the entropic part; the plain average of a paper-length run (t* = 8, the paper's four runs
doubled) agrees with the athermal value within its standard error, the zero-variance estimate
within 2 %.  Standard errors are the spread of the ensemble members' time averages.

(The small-strain test used the L = 1.2 um material, EI/(kT L) = 10, EA L/kT = 1e7, when the
runs used the biased implicit integrator.  At the paper step of that material, dt = 2.05e-5,
the Metropolis chain accepts almost no move, 0.03 even at 1.3e-6 and 0.53 at 2e-8, so an exact
paper-length run of it costs about a thousand times more steps than belongs in this file.)
"""

from __future__ import annotations

import numpy as np
import pytest

from femld.networks.paper import paper_network, paper_scene
from femld.networks.shear import strain_sweep

pytestmark = pytest.mark.validate


def _level(gamma, tstar, ensemble, seed, material="ATP-120nm"):
    net = paper_network(material=material)
    scene = paper_scene(net, tstar=tstar, steps=int(50 * tstar), ensemble=ensemble, seed=seed)
    table = strain_sweep(scene, [gamma])
    p = table.points[0]
    se = float(np.hypot(p.tau_sem, p.tau_zv_sem))
    z = (p.tau - p.tau_zv) / se
    assert not any("acceptance" in w for w in table.meta["warnings"]), table.meta["warnings"]
    assert abs(z) < 3.0, (
        f"gamma = {gamma:g}: plain tau = {p.tau:.5g} +/- {p.tau_sem:.2g} and zero-variance "
        f"{p.tau_zv:.5g} +/- {p.tau_zv_sem:.2g} (SE) should agree within 3 combined SE; got "
        f"{z:.2f}"
    )
    return p


def test_entropy_shifts_the_stress_at_small_strain():
    p = _level(2e-4, tstar=8.0, ensemble=8, seed=21)
    z = (p.tau_zv - p.tau_athermal) / p.tau_zv_sem
    assert abs(z) > 3.0, (
        f"thermal tau = {p.tau_zv:.4g} +/- {p.tau_zv_sem:.2g} (zero-variance SE) should differ "
        f"from the athermal {p.tau_athermal:.4g} by more than 3 SE at gamma = 2e-4; got "
        f"{z:.2f} SE"
    )


def test_thermal_and_athermal_agree_at_large_strain():
    p = _level(0.05, tstar=8.0, ensemble=8, seed=22)
    ath = p.tau_athermal
    z = (p.tau - ath) / p.tau_sem
    assert abs(z) < 3.0, (
        f"thermal tau = {p.tau:.4g} +/- {p.tau_sem:.2g} (SE) should agree with the athermal "
        f"{ath:.4g} within 3 SE at gamma = 5 %; got {z:.2f} SE"
    )
    assert abs(p.tau_zv - ath) < 0.02 * ath, (
        f"zero-variance tau = {p.tau_zv:.5g} +/- {p.tau_zv_sem:.2g} should lie within 2 % of the "
        f"athermal {ath:.5g} at gamma = 5 % (the entropic part is small in regime II)"
    )
