r"""Protocols: time-dependent controls that a run imposes on its model.

A protocol is a known function of time, ``p(t)`` (HOOMD-blue's variants).  Its value at the
state's time is a parameter of the state, ``State.params[protocol.key]`` (OpenMM's context
parameters), stored in checkpoints with it; the forces of that state are evaluated at it.  The
model never changes: :meth:`Protocol.model_at` gives the model under the parameter, a new
frozen :class:`~femld.model.Model` that shares every strain-free array.

:class:`femld.simulation.Simulation` applies a protocol (``Simulation(..., protocol=p)``, or
``build_simulation(..., protocol=p)``), so a driven run has the reporters, checkpoints and
bitwise resume, interrupts with partial results, memory preflight, thread policy and bounds of
every other run.  Each step from ``t_n`` to ``t_{n+1} = t_n + dt``:

1. the parameter is set to ``p(t_n + theta dt)``, the time at which the step evaluates its
   forcing (``theta``: :meth:`~femld.integrators.base.Integrator.forcing_fraction`), and the
   drag-free DOFs are brought to equilibrium under it;
2. the integrator takes the step on the model at that parameter;
3. the parameter is set to ``p(t_{n+1})`` and the drag-free DOFs are brought to equilibrium
   again; observables, reporters and bounds see this state.

The drag-free (fast) DOFs follow the strain instantly, which is why they are re-equilibrated
at each change: the step condenses them about an equilibrium start, and a start off
equilibrium by the strain increment loses ``1 - theta`` of that increment, a first-order error
in ``dt`` (it made ``G''`` five times too large at ``EA = 1e6``, ``theta = 1/2``).

Only integrators with :attr:`~femld.integrators.base.Integrator.driven_strain` can be driven
(``implicit``): a Metropolis test needs a stationary law, which a driven run does not have.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from .errors import ModelError

__all__ = ["Protocol", "StrainProtocol", "OscillatoryStrain", "StepStrain"]


class Protocol(ABC):
    """A control parameter ``value(t)`` imposed on a model during a run."""

    #: the :attr:`~femld.integrators.base.State.params` entry the protocol sets
    key: ClassVar[str]

    @abstractmethod
    def value(self, t: float) -> float:
        """The parameter at time ``t``."""

    @abstractmethod
    def model_at(self, model, value: float):
        """``model`` under the parameter ``value`` (a new model; ``model`` is unchanged)."""

    def check(self, model, integrator) -> None:
        """Refuse a model or integrator the protocol cannot drive (before any work)."""
        if not integrator.driven_strain:
            integrator.rebind(model)  # raises the integrator's own explanation

    def energy_allowance(self, model, q: np.ndarray) -> float:
        """Energy the drive may store above the start (added to the run's energy bound)."""
        return 0.0

    def describe(self) -> str:
        return type(self).__name__


class StrainProtocol(Protocol):
    """A protocol on the imposed shear strain: the Lees--Edwards ``gamma`` of a periodic cell
    or the plate strain of a ``model.shear`` scene (:meth:`femld.model.Model.at_strain`)."""

    key: ClassVar[str] = "strain"

    def model_at(self, model, value: float):
        return model.at_strain(value)

    def check(self, model, integrator) -> None:
        if model.periodic is None and model.shear is None:
            raise ModelError(
                f"{self.describe()} needs an imposed strain: give model.periodic: {{box: [...]}} "
                "(Lees-Edwards) or model.shear: {gamma: 0} (the plate)"
            )
        if model.linear:
            raise ModelError(
                f"{self.describe()} needs an extensible model (material.EA): the linear path "
                "has no imposed strain"
            )
        super().check(model, integrator)

    def _affine_energy(self, model, q: np.ndarray, gamma: float) -> float:
        """Twice the largest energy that changing the strain to ``gamma`` at fixed
        non-affine displacement adds (an upper bound on what the drive stores; the drag
        dissipates the rest), or 0 without a bath (no energy bound then)."""
        from .assembly import total_energy

        if model.bath is None:
            return 0.0
        E0 = float(np.max(total_energy(model, q)))
        E1 = float(np.max(total_energy(model.at_strain(gamma), q)))
        return 2.0 * max(0.0, E1 - E0)


class OscillatoryStrain(StrainProtocol):
    """``gamma(t) = gamma_0 + amplitude sin(omega t)`` (oscillatory shear; a negative
    ``amplitude`` drives the opposite phase, as the subtraction technique does).

    Parameters
    ----------
    gamma0 : float
        Strain about which the drive oscillates (the model's own at ``t = 0``).
    amplitude : float
        Strain amplitude (dimensionless).
    omega : float
        Angular frequency [rad / time unit].
    """

    def __init__(self, gamma0: float, amplitude: float, omega: float):
        if not (math.isfinite(amplitude) and amplitude != 0.0):
            raise ModelError(f"amplitude {amplitude}: give a nonzero finite strain amplitude")
        if not (omega > 0 and math.isfinite(omega)):
            raise ModelError(f"omega {omega}: give a positive finite angular frequency")
        self.gamma0, self.amplitude, self.omega = float(gamma0), float(amplitude), float(omega)

    def value(self, t: float) -> float:
        return self.gamma0 + self.amplitude * math.sin(self.omega * t)

    def energy_allowance(self, model, q: np.ndarray) -> float:
        return self._affine_energy(model, q, self.gamma0 + self.amplitude)

    def describe(self) -> str:
        return f"oscillatory shear (omega = {self.omega:.4g}, amplitude {self.amplitude:g})"


class StepStrain(StrainProtocol):
    """``gamma(t) = gamma_0`` at ``t = 0``, ``gamma_0 + step`` after (stress relaxation: the
    strain jumps within the first step, at its forcing time)."""

    def __init__(self, gamma0: float, step: float):
        if not math.isfinite(step):
            raise ModelError(f"step strain {step}: give a finite strain")
        self.gamma0, self.step = float(gamma0), float(step)

    def value(self, t: float) -> float:
        return self.gamma0 if t <= 0.0 else self.gamma0 + self.step

    def energy_allowance(self, model, q: np.ndarray) -> float:
        return self._affine_energy(model, q, self.gamma0 + self.step)

    def describe(self) -> str:
        return f"step strain ({self.step:g})"
