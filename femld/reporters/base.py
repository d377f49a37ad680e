"""The reporter protocol.

A reporter says when it wants data next (:meth:`Reporter.next_step`), receives one
:class:`Snapshot` per reporting step (gathered once for all reporters due at that step), and is
closed after the last step, also when the run stops on an error.  Reporters know nothing about
physics: they receive arrays and the metadata of the layer that owns them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Snapshot", "Reporter", "MemoryReporter"]


@dataclass
class Snapshot:
    """State of all ensemble members at one step.

    Attributes
    ----------
    step, t : int, float
    q : ndarray (B, n_red)
        Free DOFs (float64, full precision).
    x : ndarray (B, n_full)
        Full displacement ``P q + x0``.
    observables : dict of ndarray (B,)
        Values of the run's observables (empty when none were requested).
    accepted : ndarray (B,) of int, optional
        Moves accepted by each member since ``t = 0`` (Metropolis-adjusted integrators).
    """

    step: int
    t: float
    q: np.ndarray
    x: np.ndarray
    observables: dict[str, np.ndarray] = field(default_factory=dict)
    accepted: np.ndarray | None = None
    #: the integrator's own state (:attr:`femld.integrators.base.State.extra`)
    extra: dict = field(default_factory=dict)
    #: the run's control parameters (:attr:`femld.integrators.base.State.params`)
    params: dict = field(default_factory=dict)


class Reporter:
    """Base class: report every ``every`` steps (``every = 0``: only the first and last)."""

    def __init__(self, every: int = 1):
        if every < 0:
            raise ValueError("reporter every must be >= 0")
        self.every = int(every)

    def start(self, sim, state) -> None:
        """Called once before the first step (metadata, static data)."""

    def next_step(self, step: int, n_steps: int) -> int:
        """First step after ``step`` at which this reporter wants a snapshot."""
        if self.every == 0:
            return n_steps
        return min((step // self.every + 1) * self.every, n_steps)

    def wants(self, step: int, n_steps: int) -> bool:
        return step == n_steps or (self.every > 0 and step % self.every == 0)

    def report(self, sim, snap: Snapshot) -> None:
        """Consume one snapshot."""

    def close(self, sim, state, error: BaseException | None = None) -> None:
        """Always called after the last step, also when the run stopped on an error."""


class MemoryReporter(Reporter):
    """Keeps every reported state in memory: ``steps``, ``times``, ``q`` (n, B, n_red)."""

    def __init__(self, every: int = 1):
        super().__init__(every)
        self._steps: list[int] = []
        self._times: list[float] = []
        self._q: list[np.ndarray] = []
        self.closed = False
        self.error: Any = None

    def report(self, sim, snap: Snapshot) -> None:
        if self._steps and self._steps[-1] == snap.step:
            return
        self._steps.append(snap.step)
        self._times.append(snap.t)
        self._q.append(snap.q.copy())

    def close(self, sim, state, error=None) -> None:
        self.closed = True
        self.error = error

    @property
    def steps(self) -> np.ndarray:
        return np.asarray(self._steps, dtype=np.int64)

    @property
    def times(self) -> np.ndarray:
        return np.asarray(self._times)

    @property
    def q(self) -> np.ndarray:
        return np.asarray(self._q)
