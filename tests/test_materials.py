"""Material presets and reduced units: the paper's actin numbers at L = 120 nm."""

from __future__ import annotations

import pytest

import femld
from femld.materials import PRESETS, preset, reduced_material, thermal_energy


def test_actin_at_120_nm_gives_the_papers_reduced_parameters():
    m = reduced_material("F-ATP-actin", 120e-9)
    assert m["EI"] == pytest.approx(100.0, rel=1e-12)  # L_p / L
    assert m["EA"] == pytest.approx(1e6, rel=0.15)  # EA L / kT with EA ~ 35-37 nN


def test_adp_actin_is_softer_and_presets_build_scenes():
    atp, adp = reduced_material("F-ATP-actin", 1.2e-6), reduced_material("F-ADP-actin", 1.2e-6)
    assert adp["EI"] < atp["EI"] and adp["EA"] < atp["EA"]
    f = femld.Filament(
        id="f", points=[[0, 0], [1, 0]], n_elements=4, material=femld.Material(**adp)
    )
    assert f.material.EI == pytest.approx(7.5)
    assert set(PRESETS) == {"F-ATP-actin", "F-ADP-actin", "microtubule"}


def test_thermal_energy_and_bad_input():
    assert thermal_energy(298.0) == pytest.approx(4.114e-21, rel=1e-3)
    with pytest.raises(ValueError, match="known"):
        preset("spaghetti")
    with pytest.raises(ValueError, match="positive length"):
        reduced_material("microtubule", 0.0)
    with pytest.raises(ValueError, match="absolute temperature"):
        thermal_energy(-1.0)
