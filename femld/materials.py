"""Physical material presets and their conversion to femld's reduced units.

Presets are in SI units with literature values (rules of thumb, not measurements of one sample):

========================  ===================  ===================  =============================
preset                    persistence length   stretch rigidity EA  source of the numbers
========================  ===================  ===================  =============================
``F-ATP-actin``           12 um (10-17 um)     36 nN (35-37 nN)     Boal 2002; Liu & Pollack 2002
``F-ADP-actin``           9 um                 31 nN                ADP-actin is softer
``microtubule``           5.2 mm               1.5 uN               Gittes et al. 1993 (typical)
========================  ===================  ===================  =============================

Reduced units (as used by the examples): lengths in units of a mesh size ``L``, energies in
``kT``, so ``EI -> EI / (kT L) = L_p / L`` and ``EA -> EA L / kT``.  For actin with
``L = 120 nm`` this gives the paper's ``EI/(kT L) = 100`` and ``EA L/kT = 1e6``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BOLTZMANN", "MaterialPreset", "PRESETS", "preset", "reduced_material", "thermal_energy"]

#: Boltzmann constant [J/K]
BOLTZMANN = 1.380649e-23


def thermal_energy(temperature_K: float = 298.0) -> float:
    """``k_B T`` in joules (4.11e-21 J at 298 K)."""
    if temperature_K <= 0:
        raise ValueError(f"temperature_K = {temperature_K}; give an absolute temperature > 0")
    return BOLTZMANN * temperature_K


@dataclass(frozen=True)
class MaterialPreset:
    """A filament material in SI units.

    Attributes
    ----------
    name : str
    persistence_length_m : float
        ``L_p = EI / kT`` at ``temperature_K`` [m].
    EA_N : float
        Stretching rigidity [N].
    temperature_K : float
        Temperature at which ``L_p`` is quoted [K].
    """

    name: str
    persistence_length_m: float
    EA_N: float
    temperature_K: float = 298.0

    @property
    def EI_Jm(self) -> float:
        """Bending rigidity ``EI = kT L_p`` [J m]."""
        return thermal_energy(self.temperature_K) * self.persistence_length_m


PRESETS = {
    "F-ATP-actin": MaterialPreset("F-ATP-actin", 12e-6, 36e-9),
    "F-ADP-actin": MaterialPreset("F-ADP-actin", 9e-6, 31e-9),
    "microtubule": MaterialPreset("microtubule", 5.2e-3, 1.5e-6),
}


def preset(name: str) -> MaterialPreset:
    """The preset ``name`` (raises naming the known presets)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown material preset {name!r}; known: {sorted(PRESETS)}") from None


def reduced_material(name_or_preset, length_m: float, temperature_K: float | None = None) -> dict:
    """``{"EI": EI/(kT L), "EA": EA L/kT}`` for a scene's ``material`` in reduced units.

    Parameters
    ----------
    name_or_preset : str or MaterialPreset
    length_m : float
        The length unit ``L`` of the scene [m] (e.g. the filament or mesh length).
    temperature_K : float, optional
        Temperature of the simulation (default: the preset's).
    """
    p = preset(name_or_preset) if isinstance(name_or_preset, str) else name_or_preset
    if length_m <= 0:
        raise ValueError(f"length_m = {length_m}; give a positive length in metres")
    kT = thermal_energy(temperature_K or p.temperature_K)
    return {"EI": p.EI_Jm / (kT * length_m), "EA": p.EA_N * length_m / kT}
