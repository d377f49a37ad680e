"""The source paper's network set-up (Figs. 5-10) as ready scenes, in reduced units.

Reduced units: lengths in the mesh size ``L``, energies in ``kT``, drag ``xi = 1``, so time is
in ``xi L^4 / (kT L)`` and the paper's dimensionless time is ``t* = pi^4 t EI / (xi L^4)``.
The box is ``3L x 3L`` (``H = 3``); materials follow :mod:`femld.materials`:

=================  =============  ==============  =====================================
mesh size          EI / (kT L)    EA L / kT       material
=================  =============  ==============  =====================================
120 nm             100            1e6             F-ATP-actin (paper: Figs. 6, 7a, 9)
1.2 um             10             1e7             F-ATP-actin (paper: Fig. 7b)
120 nm             75             8.4e5           F-ADP-actin (paper: Fig. 10)
=================  =============  ==============  =====================================

Networks are Mikado networks of 20 straight filaments of length ``2.5 L`` cut at the box edges,
pruned of dangling ends and of clusters that do not span the box, meshed with elements of at
most ``0.3 L`` (139 elements for the default seed 3; the paper's network has 141).
"""

from __future__ import annotations

import math

from ..scene import IntegratorSpec, Material, ModelSpec, RunSpec, Scene, SimpleShear, ThermalBath
from .mikado import mikado

__all__ = [
    "PAPER_MATERIALS",
    "paper_material",
    "paper_network",
    "paper_scene",
    "time_from_tstar",
]

#: (EI/(kT L), EA L/kT) by name, as in the paper's Figs. 7 and 10
PAPER_MATERIALS = {
    "ATP-120nm": (100.0, 1e6),
    "ATP-1.2um": (10.0, 1e7),
    "ADP-120nm": (75.0, 8.4e5),
}


def paper_material(name: str = "ATP-120nm") -> Material:
    """Reduced :class:`~femld.scene.Material` of one of :data:`PAPER_MATERIALS`."""
    try:
        EI, EA = PAPER_MATERIALS[name]
    except KeyError:
        raise ValueError(
            f"unknown paper material {name!r}; known: {', '.join(PAPER_MATERIALS)}"
        ) from None
    return Material(EI=EI, EA=EA)


def time_from_tstar(tstar: float, EI: float, xi: float = 1.0, L: float = 1.0) -> float:
    """Time ``t`` for the paper's dimensionless ``t* = pi^4 t EI / (xi L^4)``."""
    return tstar * xi * L**4 / (math.pi**4 * EI)


def paper_network(
    seed: int = 3,
    material: Material | str = "ATP-120nm",
    n_filaments: int = 20,
    filament_length: float = 2.5,
    element_size: float = 0.3,
    frame: str = "corotational",
    element: str = "beam2d",
    element_options: dict | None = None,
) -> ModelSpec:
    """A ``3L x 3L`` Mikado network under the simple-shear protocol (``gamma = 0``).

    The bath is ``kT = 1``, ``xi = 1`` with fast axial motion and the consistent noise; use
    ``spec.model_copy(update={"bath": None})`` for the athermal network.
    """
    mat = paper_material(material) if isinstance(material, str) else material
    opts = {"frame": frame, **(element_options or {})}
    return mikado(
        n_filaments,
        length=filament_length,
        box=(3.0, 3.0),
        seed=seed,
        element_size=element_size,
        material=mat,
        bath=ThermalBath(kT=1.0, xi=1.0, noise="consistent"),
        element=element,
        element_options=opts,
        shear=SimpleShear(gamma=0.0),
    )


def paper_scene(
    network: ModelSpec,
    tstar: float = 8.0,
    steps: int = 400,
    ensemble: int = 4,
    seed: int = 0,
    burn_in_fraction: float = 0.25,
    sample_every: int = 2,
    integrator: str | None = None,
    theta: float | None = None,
) -> Scene:
    r"""A run of ``network`` for the paper's ``t*`` (default 8): thermal sampling with a
    bath, relaxation dynamics without.

    The run lasts ``t_end = t* xi L^4 / (pi^4 EI)`` (``EI`` the smallest bending rigidity of the
    network) in ``steps`` steps, ``dt = t_end / steps`` (the paper's ``dt = 2.05e-6`` for
    ``EI = 100`` and the defaults), with ``ensemble`` independent members, the first
    ``burn_in_fraction`` of the run discarded and a sample every ``sample_every`` steps.

    Parameters
    ----------
    integrator : {"metropolis", "implicit"}, optional
        Default ``metropolis`` for a network with a bath, ``implicit`` (relaxation dynamics)
        for one without.  ``metropolis`` samples the Boltzmann distribution ``exp(-U_eff / kT)``
        exactly at any ``dt``, so thermal averages carry no time-step bias and the
        zero-variance estimator is valid; the scene then observes ``shear_force`` and
        ``shear_stress`` both plainly and with ``estimator: zero-variance`` (keys
        ``shear_force:zv``, ``shear_stress:zv``).  ``implicit`` (every member linearised at every
        step) is faster per step but its stationary distribution on a nonlinear network
        carries the time-step error of the linearised step; its scene observes the plain keys
        only, the zero-variance means being shifted by that bias.  The Metropolis acceptance
        at the paper ``dt`` is 0.3-0.4 for ``ATP-120nm`` (``dt = 2.05e-6``, the linearised
        proposal) and about 0.7 for ``ATP-1.2um`` (``dt = 2.05e-5``, EA L/kT = 1e7: the
        projected proposal, which keeps the stiff stretching shells; the linearised one accepts
        nothing there); :func:`~femld.networks.shear.strain_sweep` warns about levels that
        hardly move.
    theta : float, optional
        Implicitness of the step.  Default ``1`` (the stiff modes decorrelate in one step),
        except for an integrator that chooses its own (``default_theta`` None: ``metropolis``
        takes 1 where its proposal is formed densely and 1/2, the only sparse form, above
        :attr:`femld.integrators.metropolis.Metropolis.DENSE_MAX` slow DOFs).
    """
    from .. import registry
    from ..scene import ObservableSpec

    EI = min(f.material.EI for f in network.filaments)
    t_end = time_from_tstar(tstar, EI)
    if integrator is None:  # the exact sampler needs a temperature
        integrator = "metropolis" if network.bath is not None else "implicit"
    cls = registry.integrators.get(integrator)
    if theta is None and cls.default_theta is not None:
        theta = 1.0
    options = {} if theta is None else {"theta": float(theta)}
    observe = [ObservableSpec(name="shear_force"), ObservableSpec(name="shear_stress")]
    if cls.exact_equilibrium:
        observe += [ObservableSpec(name=o.name, estimator="zero-variance") for o in observe]
    return Scene(
        model=network,
        integrator=IntegratorSpec(type=integrator, dt=t_end / steps, **options),
        run=RunSpec(
            t_end=t_end,
            burn_in=burn_in_fraction * t_end,
            ensemble=ensemble,
            seed=seed,
            sample_every=sample_every,
        ),
        observe=observe,
    )
