"""Physical material presets and their conversion to femld's reduced units.

Presets are in SI units with literature values (rules of thumb, not measurements of one sample):

========================  ===================  ===================  =============================
preset                    persistence length   stretch rigidity EA  source of the numbers
========================  ===================  ===================  =============================
``F-ATP-actin``           12 um (10-17 um)     36 nN (35-37 nN)     Boal 2002; Liu & Pollack 2002
``F-ADP-actin``           9 um                 31 nN                ADP-actin is softer
``microtubule``           5.2 mm               1.5 uN               Gittes et al. 1993 (typical)
========================  ===================  ===================  =============================

Twist-bend data (Eq. 20 of De la Cruz et al. 2010, ``2U/kT = L_B k1^2 + L_T k3^2 +
2 L_TB k1 k3``) exist for ``F-ATP-actin`` only.  They are the torsional persistence length
``L_T = 1.4 um`` and the coupling length ``L_TB = 0.4 um`` that the FEM-LD paper takes from
De la Cruz et al.  Torsional persistence lengths in the literature spread over more than an
order of magnitude, from below 1 um to ~10-20 um, depending on the method (fluorescence and
EPR anisotropy, micromanipulation, magnetic tweezers).  Treat ``L_T`` and ``L_TB`` as model
inputs, not as established constants.  :func:`twist_bend_material` converts them to a
:class:`femld.Material` with ``GJ = kT L_T`` and ``twist_bend = kT L_TB`` in reduced units.

Reduced units (as used by the examples): lengths in units of a mesh size ``L``, energies in
``kT``, so ``EI -> EI / (kT L) = L_p / L`` and ``EA -> EA L / kT``.  For actin with
``L = 120 nm`` this gives the paper's ``EI/(kT L) = 100`` and ``EA L/kT = 1e6``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "BOLTZMANN",
    "MaterialPreset",
    "PRESETS",
    "preset",
    "reduced_material",
    "reduced_twist_bend",
    "thermal_energy",
    "twist_bend_material",
]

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
    torsion_length_m : float, optional
        Torsional persistence length ``L_T = GJ / kT`` [m] (Eq. 20); None when unknown.
    twist_bend_length_m : float, optional
        Twist-bend coupling length ``L_TB = g / kT`` [m] (Eq. 20); None when unknown.
    """

    name: str
    persistence_length_m: float
    EA_N: float
    temperature_K: float = 298.0
    torsion_length_m: float | None = None
    twist_bend_length_m: float | None = None

    @property
    def EI_Jm(self) -> float:
        """Bending rigidity ``EI = kT L_p`` [J m]."""
        return thermal_energy(self.temperature_K) * self.persistence_length_m


PRESETS = {
    "F-ATP-actin": MaterialPreset(
        "F-ATP-actin", 12e-6, 36e-9, torsion_length_m=1.4e-6, twist_bend_length_m=0.4e-6
    ),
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


def reduced_twist_bend(
    name_or_preset,
    length_m: float,
    temperature_K: float | None = None,
    persistence: str = "twist-free",
) -> dict:
    """``{"EI", "EA", "GJ", "twist_bend"}`` in reduced units (energies in kT, lengths in L).

    ``GJ = L_T / L`` and ``twist_bend = L_TB / L``.  ``persistence`` says what the preset's
    persistence length ``L_p`` is:

    ``twist-free`` (default)
        the measured ``L_p`` of a free filament, whose twist relaxes.  Then
        ``L_p = L_B - L_TB^2/L_T``, and the bare rigidity is ``EI = (L_p + L_TB^2/L_T)/L``.
        ``beam2d-twistbend`` with ``twist: free`` reproduces ``L_p / L`` exactly, and
        ``twist: locked`` gives the stiffer ``L_B / L``.  For actin at ``L = 120 nm`` these
        are 100 and 100.95, the paper's 100 and 101.
    ``bare``
        ``L_p`` is ``L_B`` itself: ``EI = L_p / L``, and the free twist softens it.
    """
    p = preset(name_or_preset) if isinstance(name_or_preset, str) else name_or_preset
    if p.torsion_length_m is None or p.twist_bend_length_m is None:
        have = sorted(k for k, v in PRESETS.items() if v.torsion_length_m is not None)
        raise ValueError(
            f"material preset {p.name!r} has no twist-bend data (torsion_length_m, "
            f"twist_bend_length_m); presets with it: {have}"
        )
    if persistence not in ("twist-free", "bare"):
        raise ValueError(f"persistence = {persistence!r}; use 'twist-free' or 'bare'")
    m = reduced_material(p, length_m, temperature_K)
    # rigidities are kT0 L_x at the preset's temperature T0, as EI is in reduced_material
    scale = thermal_energy(p.temperature_K) / thermal_energy(temperature_K or p.temperature_K)
    GJ = scale * p.torsion_length_m / length_m
    g = scale * p.twist_bend_length_m / length_m
    if persistence == "twist-free":
        m["EI"] = m["EI"] + g**2 / GJ
    return {"EI": m["EI"], "EA": m["EA"], "GJ": GJ, "twist_bend": g}


def twist_bend_material(
    name_or_preset,
    length_m: float,
    temperature_K: float | None = None,
    persistence: str = "twist-free",
    extensible: bool = True,
):
    """A :class:`femld.Material` with ``EI``, ``EA``, ``GJ`` and ``twist_bend`` in reduced units.

    The material is for the ``beam2d-twistbend`` and ``beam3d-twistbend`` elements.
    ``length_m`` is the scene's length unit (for example the mesh size), and
    ``persistence`` is as in :func:`reduced_twist_bend`.  With ``extensible=False`` the
    material has no ``EA``, which selects the linear, inextensible path.
    """
    from .scene import Material

    m = reduced_twist_bend(name_or_preset, length_m, temperature_K, persistence)
    if not extensible:
        m.pop("EA")
    return Material(**m)
