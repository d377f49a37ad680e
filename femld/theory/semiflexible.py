r"""High-frequency viscoelasticity of semiflexible filaments: Gittes--MacKintosh and Morse.

A weakly bending filament (bending stiffness ``kappa = EI``, persistence length ``l_p = kappa /
kT``, transverse drag ``zeta`` per length) in a solvent that is sheared affinely is stretched
along its axis by ``epsilon = n_x n_y gamma`` (``n`` its direction).  Its undulations store
length; pulling it out needs a tension ``delta tau = epsilon / alpha(omega)``, where the
longitudinal compliance follows from the relaxation of the transverse modes ``u_q`` (``zeta
du_q/dt = -(kappa q^4 + tau q^2) u_q + noise``, ``d - 1`` polarizations):

.. math::
    \alpha(\omega) = \frac{(d-1)\,kT}{\ell} \sum_{k \ne 0}
        \frac{q^2}{(\kappa q^2 + \tau_0)\,(i\omega\zeta + 2 q^2(\kappa q^2 + \tau_0))},
    \qquad q = 2\pi k / \ell ,

(``ell`` the length over which the constraint acts; ``e^{i omega t}`` convention, ``G* = G' + i
G''``).  For ``tau_0 = 0`` and ``ell -> infinity`` the sum becomes an integral and

.. math::
    \frac{1}{\alpha} = \frac{2}{d-1}\,\kappa\,\ell_p
        \left(\frac{2 i \omega \zeta}{\kappa}\right)^{3/4} ,
    \qquad
    G^*(\omega) = \rho\,\langle (n_x n_y)^2 \rangle\,\frac{1}{\alpha} ,

``rho`` the contour length per volume (per area in 2D).  In 3D with isotropic orientations
(``<(n_x n_y)^2> = 1/15``) this is Gittes & MacKintosh 1998 (Phys. Rev. E 58, R1241) and
Morse 1998 (Macromolecules 31, 7044), ``G* = (1/15) rho kappa l_p (-2 i zeta / kappa)^{3/4}
omega^{3/4}`` in their ``e^{-i omega t}`` convention; the phase is ``3 pi / 8``.  In 2D (one
polarization) ``1 / alpha`` is twice as large.  The asymptote holds for ``2 pi / ell << q_omega
<< 1 / h`` and ``q_omega l_p >> 1``, ``q_omega = (omega zeta / (2 kappa))^{1/4}``.

:func:`periodic_filament_modulus` keeps what the asymptote drops for a filament closed on
itself through a periodic cell (no ends): the discrete modes, a mean tension ``tau_0``, the
axial compliance ``1 / EA`` in series and the ratio of projected to contour length.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "gittes_mackintosh_modulus",
    "periodic_filament_modulus",
    "stored_length",
    "longitudinal_compliance",
]


def gittes_mackintosh_modulus(
    omega,
    rho: float,
    kappa: float,
    kT: float,
    zeta: float,
    dimension: int = 3,
    orientation: float | None = None,
) -> np.ndarray:
    """``G*(omega)`` (complex, ``G' + i G''``) of a dilute suspension, the asymptote above.

    Parameters
    ----------
    omega : array_like
        Angular frequencies [1 / time].
    rho : float
        Contour length per volume (3D) or area (2D) [1 / length^2 or 1 / length].
    kappa, kT, zeta : float
        Bending stiffness [energy length], temperature [energy], transverse drag per length
        [force time / length^2].
    dimension : {2, 3}
        Polarizations ``d - 1`` of the undulations.
    orientation : float, optional
        ``<(n_x n_y)^2>``; default the isotropic value, 1/15 in 3D, 1/8 in 2D.
    """
    d = int(dimension)
    if orientation is None:
        orientation = 1.0 / 15.0 if d == 3 else 1.0 / 8.0
    w = np.asarray(omega, float)
    lp = kappa / kT
    return orientation * rho * (2.0 / (d - 1)) * kappa * lp * (2j * w * zeta / kappa) ** 0.75


def _modes(length: float, kmax: int) -> np.ndarray:
    k = np.arange(1, kmax + 1, dtype=float)
    return 2.0 * math.pi * k / length


def stored_length(length: float, kappa: float, kT: float, tension: float, dimension: int) -> float:
    """Mean stored length per contour length, ``<Delta S> / ell = ((d-1) kT / (2 ell))
    sum_{k != 0} 1 / (kappa q^2 + tau_0)``, in closed form (``sum_{k != 0} 1/(k^2 + a^2) =
    (pi / a) coth(pi a) - 1 / a^2``)."""
    d = int(dimension)
    a2 = tension * length**2 / (4 * math.pi**2 * kappa)
    if a2 > 1e-8:
        a = math.sqrt(a2)
        s = math.pi / a / math.tanh(math.pi * a) - 1.0 / a2
    else:
        s = math.pi**2 / 3.0 - a2 * math.pi**4 / 45.0
    return (d - 1) * kT / (2 * length) * length**2 / (4 * math.pi**2 * kappa) * s


def longitudinal_compliance(
    omega,
    length: float,
    kappa: float,
    kT: float,
    zeta: float,
    tension: float = 0.0,
    dimension: int = 3,
    kmax: int = 200_000,
) -> np.ndarray:
    """``alpha(omega)`` of the module docstring (strain per tension, complex), summed over
    ``|k| <= kmax`` (the tail is ``O((q_omega ell / kmax)^3)`` relative)."""
    d = int(dimension)
    q = _modes(length, kmax)[None, :]
    w = np.atleast_1d(np.asarray(omega, float))[:, None]
    lam = q**2 * (kappa * q**2 + tension)
    terms = q**2 / ((kappa * q**2 + tension) * (1j * w * zeta + 2.0 * lam))
    return 2.0 * (d - 1) * kT / length * terms.sum(axis=1)  # 2: k and -k


def periodic_filament_modulus(
    omega,
    *,
    length: float,
    projected: float,
    volume: float,
    nxny: float,
    kappa: float,
    kT: float,
    zeta: float,
    tension: float = 0.0,
    EA: float = math.inf,
    dimension: int = 3,
) -> np.ndarray:
    """Mean-field ``G*(omega)`` of one filament closed on itself through a periodic cell.

    The end-to-end vector of one period (length ``projected``) follows the affine strain, so
    ``epsilon = n_x n_y gamma`` stretches it; the contour ``length`` splits that between the
    stored length and the elastic stretch, ``delta R / R = (ell / R) alpha delta tau + delta tau
    / EA``, and the tension projects back on the shear stress: ``G* = (R / V) (n_x n_y)^2 delta
    tau / epsilon``.  ``tension`` is the mean tension about which the modes fluctuate.
    """
    alpha = longitudinal_compliance(omega, length, kappa, kT, zeta, tension, dimension)
    comp = (length / projected) * alpha + 1.0 / EA
    return (projected / volume) * nxny**2 / comp
