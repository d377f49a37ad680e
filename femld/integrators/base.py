"""Integrator protocol and the state it advances.

An integrator is a small class around a step ``step(state) -> state`` built for one compiled
model and one time step.  The state carries the reduced DOFs with a leading ensemble axis, the
time, the step count and its own ``numpy.random.Generator``; nothing else is hidden anywhere.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import ModelError, StabilityError

__all__ = ["State", "Integrator", "StabilityError", "advance_linear_chain"]


@dataclass
class State:
    """Simulation state.

    Attributes
    ----------
    q : ndarray (B, n_red)
        Free DOFs of each ensemble member.
    t : float
        Simulated time.
    step : int
        Steps taken since ``t = 0``.
    rng : numpy.random.Generator
        The random stream; never touched on a model without a bath.
    accepted : ndarray (B,) of int, optional
        Moves accepted by each member since ``t = 0`` (Metropolis-adjusted integrators; None
        for the others).  Part of the state: checkpoints store it, so a resumed run reports
        the same acceptance as the uninterrupted one.
    extra : dict of str to ndarray
        Whatever else an integrator carries from step to step (e.g. ``implicit`` with
        ``tangent: shared`` keeps the state its shared tangent was linearised about).  Part of
        the state: checkpoints store every entry, so that a run split at any step, or resumed
        from a checkpoint, repeats the uninterrupted run bitwise.
    params : dict of str to float
        The run's time-dependent control parameters at ``t`` (OpenMM's context parameters):
        ``"strain"``, the shear strain a protocol imposes (:mod:`femld.protocols`), which the
        forces of this state are evaluated at.  Empty for a run without a protocol.  Part of
        the state: checkpoints store it.
    """

    q: np.ndarray
    t: float
    step: int
    rng: np.random.Generator
    accepted: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)

    @classmethod
    def initial(cls, model, ensemble: int, seed: int, q0: np.ndarray | None = None) -> State:
        q0 = model.initial_q() if q0 is None else q0
        q = np.array(q0, float, ndmin=2)
        if q.shape != (ensemble, model.n_red):
            q = np.broadcast_to(q, (ensemble, model.n_red)).copy()
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
        return cls(q=q, t=0.0, step=0, rng=rng)


class Integrator(ABC):
    """Base class: subclasses set ``name`` and implement :meth:`step`.

    Parameters
    ----------
    model : Model
        Compiled model.
    dt : float
        Time step.
    **options
        Scheme-specific options from the scene's integrator spec.
    """

    name: ClassVar[str]
    option_names: ClassVar[tuple[str, ...]] = ()
    #: True when the chain's stationary law is exactly ``exp(-U_eff / kT)`` on every model (a
    #: Metropolis-adjusted step); :meth:`samples_exactly` decides per model and options
    exact_equilibrium: ClassVar[bool] = False
    #: the theta a time-step rule assumes when the scene gives none (None: the scheme's own)
    default_theta: ClassVar[float | None] = 0.5
    #: random numbers drawn per member and step (the memory estimate counts them)
    n_random: int = 0
    #: True when the integrator can follow a time-dependent imposed strain
    #: (:meth:`rebind`, driven by a :mod:`femld.protocols` protocol)
    driven_strain: ClassVar[bool] = False
    #: True when the step's sparse factorisations go through a
    #: :class:`femld.linalg.PatternSolver`, whose backend the scene's ``solver`` section sets
    uses_linear_solver: ClassVar[bool] = False

    def __init__(self, model, dt: float, **options: Any):
        self.check_options(options)
        if not (dt > 0 and np.isfinite(dt)):
            raise ModelError(f"integrator.dt = {dt}; give a positive finite time step")
        self.model = model
        self.dt = float(dt)
        self.options = options
        #: the linear-solver backend (``solver.backend`` of the scene; :meth:`set_linear_solver`)
        self.linear_solver = "auto"
        self._pattern_solver = None

    def sparse_factorisations(self) -> bool:
        """True when the steps factorise sparse matrices through :meth:`pattern_solver` (False
        for dense paths and for integrators that do not use the backends)."""
        return False

    def pattern_solver(self):
        """The :class:`femld.linalg.PatternSolver` of the steps' factorisations (made once)."""
        if self._pattern_solver is None:
            from ..linalg import PatternSolver

            self._pattern_solver = PatternSolver(self.linear_solver)
        return self._pattern_solver

    def set_linear_solver(self, backend: str) -> None:
        """Use the backend ``backend`` (``auto``, ``sparse-lu``, ``pardiso``) for the step's
        sparse factorisations; refused, before any work, where it is not installed or where
        this integrator does not factorise through the backends (a setting without effect)."""
        from ..linalg import resolve_backend

        if backend != "auto" and not self.uses_linear_solver:
            raise ModelError(
                f"solver.backend = {backend!r}: the {self.name!r} integrator does not "
                "factorise through the solver backends (its factorisations are SuperLU's); "
                "drop the solver section or use backend: auto"
            )
        try:
            resolve_backend(backend, self.model.n_red)
        except ValueError as e:
            raise ModelError(f"solver.backend: {e}") from None
        self.linear_solver = backend
        self._pattern_solver = None

    @classmethod
    def check_options(cls, options) -> None:
        """Refuse option names the integrator does not take (before any set-up work)."""
        unknown = set(options) - set(cls.option_names)
        if unknown:
            raise ModelError(
                f"integrator: option(s) {sorted(unknown)} not understood by {cls.name!r}; "
                f"it accepts {list(cls.option_names) or 'no options'}"
            )

    @classmethod
    def from_spec(cls, model, spec) -> Integrator:
        cls.check_options(spec.options)
        return cls(model, spec.dt, **spec.options)

    @classmethod
    def recommended_dt(
        cls, model, accuracy: float = 0.01, theta: float | None = None, scales=None
    ) -> tuple[float, str]:
        """Recommended ``dt`` for relative accuracy ``accuracy`` on the slowest mode and the rule
        that set it (``femld validate``, ``--dt auto``); ``scales`` are the model's
        :class:`femld.timestep.TimeScales`.  An integrator without a rule says so."""
        raise ModelError(
            f"integrator {cls.name!r} has no time-step rule; give integrator.dt explicitly"
        )

    @classmethod
    def dt_variants(cls, model) -> list[tuple[str, dict[str, Any]]]:
        """The settings ``(label, options)`` that ``femld validate`` lists a recommended dt for
        on ``model`` (none by default)."""
        return []

    def stability_limit(self) -> float | None:
        """Largest stable ``dt`` (None if unconditionally stable)."""
        return None

    # -- capabilities (what the estimators, the memory check and the CLI ask) -------------------
    def samples_exactly(self) -> bool:
        """True when this integrator, on this model with these options, samples
        ``exp(-U_eff / kT)`` exactly, as the zero-variance (Stein) estimators need."""
        return self.exact_equilibrium

    def per_member_tangents(self) -> bool:
        """True when a step holds a dense ``n x n`` tangent for every member (the memory check
        counts ``B n^2`` floats for it)."""
        return False

    def memory_advice(self) -> str:
        """An option of this integrator that lowers its memory, for the out-of-memory message
        (empty when there is none)."""
        return ""

    def forcing_fraction(self) -> float:
        """Where in a step its forces are evaluated, as a fraction of ``dt`` (the theta of a
        theta-method): a protocol imposes the strain of ``t + fraction dt`` for the step."""
        return 1.0

    def rebind(self, model) -> None:
        """Step from now on on ``model``, the model this integrator was built for under
        another imposed strain (:meth:`femld.model.Model.at_strain`).  Only integrators with
        :attr:`driven_strain` can."""
        raise ModelError(
            f"integrator {self.name!r} cannot follow a time-dependent strain (a driven run has "
            "no stationary law for a Metropolis test, and an explicit step would need dt below "
            "the stiff modes); use the implicit integrator"
        )

    @abstractmethod
    def step(self, state: State) -> State:
        """Advance ``state`` by one step of ``dt``."""

    def advance(self, state: State, n: int) -> State:
        """Take ``n`` steps (subclasses may fuse them)."""
        for _ in range(n):
            state = self.step(state)
        return state

    def summary_items(self, state: State) -> dict[str, Any]:
        """Items the run summary reports of this integrator at ``state`` (none by default)."""
        return {}

    def describe(self) -> list[str]:
        lim = self.stability_limit()
        lines = [f"integrator: {self.name}, dt = {self.dt:.6g}"]
        if lim is not None:
            lines.append(f"stability limit: dt < {lim:.6g} (dt / limit = {self.dt / lim:.3g})")
        else:
            lines.append("stability limit: none (unconditionally stable)")
        return lines


def advance_linear_chain(q, rng, n, MT, DT=None, b=None, block_floats=2_000_000):
    """``n`` steps of the linear chain ``q' = q M^T + b + z D^T`` (rows of ``q`` = members).

    Random numbers are drawn and mapped in blocks of at most ``block_floats`` floats; the stream
    is the same for every block size (``standard_normal`` fills arrays sequentially), so results
    do not depend on how a run is split.  No random number is drawn when ``DT`` is None.
    """
    B, nq = q.shape
    m = 0 if DT is None else DT.shape[0]
    block = max(1, block_floats // max(1, B * max(m, nq)))
    done = 0
    while done < n:
        k = min(block, n - done)
        add = None
        if DT is not None:
            add = rng.standard_normal((k, B, m)) @ DT
            if b is not None:
                add += b
        elif b is not None:
            add = np.broadcast_to(b, (k, B, nq))
        if add is None:
            for _ in range(k):
                q = q @ MT
        else:
            for i in range(k):
                q = q @ MT + add[i]
        done += k
    return q
