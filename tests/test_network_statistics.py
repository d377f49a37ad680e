"""Thermal vs athermal shear stress of the paper-size network (marker ``validate``).

Small strain: the network of Fig. 5 with the L = 1.2 um material (Fig. 7b: EI/(kT L) = 10,
EA L/kT = 1e7), whose entropic regime is the clearest.  Large strain: the L = 120 nm material
at gamma = 5 % (tau/G0 = 0.035, the bending regime II).  (With L = 1.2 um the thermal stress
stays well above the athermal one up to gamma = 20 %, where the athermal network has softened
by buckling: thermal fluctuations stiffen the softened network, smoothly in kT.)

At small strain the thermal average of the plate force differs from the athermal static value
(entropy dominates, regime I); at large strain the elastic stress dwarfs the entropic part and
the two agree within the standard error of a paper-length run (t* = 8, the paper's four runs
doubled).  The standard error is the spread of the ensemble members' time averages.
"""

from __future__ import annotations

import pytest

from femld.networks.paper import paper_network, paper_scene
from femld.networks.shear import strain_sweep

pytestmark = pytest.mark.validate


def _level(gamma, tstar, ensemble, seed, material="ATP-1.2um"):
    net = paper_network(material=material)
    scene = paper_scene(net, tstar=tstar, steps=int(50 * tstar), ensemble=ensemble, seed=seed)
    p = strain_sweep(scene, [gamma]).points[0]
    return p.tau, p.tau_sem, p.tau_athermal


def test_entropy_shifts_the_stress_at_small_strain():
    tau, sem, ath = _level(2e-4, tstar=8.0, ensemble=8, seed=21)
    z = (tau - ath) / sem
    assert abs(z) > 3.0, (
        f"thermal tau = {tau:.4g} +/- {sem:.2g} (SE) should differ from the athermal {ath:.4g} "
        f"by more than 3 SE at gamma = 2e-4; got {z:.2f} SE"
    )


def test_thermal_and_athermal_agree_at_large_strain():
    tau, sem, ath = _level(0.05, tstar=8.0, ensemble=8, seed=22, material="ATP-120nm")
    z = (tau - ath) / sem
    assert abs(z) < 3.0, (
        f"thermal tau = {tau:.4g} +/- {sem:.2g} (SE) should agree with the athermal {ath:.4g} "
        f"within 3 SE at gamma = 5 %; got {z:.2f} SE"
    )
    assert abs(tau - ath) < 0.02 * ath
