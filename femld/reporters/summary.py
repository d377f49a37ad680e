"""Rebuilding ``summary.json`` outside :meth:`Simulation.run` (replay, resume).

:func:`run_summary` produces exactly the dictionary that ``femld run`` writes, from samples
gathered elsewhere (recomputed from a recording, or stitched together from a checkpoint and the
resumed run), by going through the simulation's own summary code, so the two cannot drift apart.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..integrators.base import State

__all__ = ["run_summary"]


def run_summary(sim, times, steps, samples: dict, state: State, wall: float) -> dict[str, Any]:
    """Summary dict of ``sim`` (a :class:`femld.Simulation`) for the given samples.

    ``samples`` maps observable keys to arrays (n_samples, B); ``state`` is the final state (its
    ``step`` and ``t`` are reported as ``steps`` and ``t_end``).
    """
    from ..simulation import Result

    times = np.asarray(times, float)
    n = len(times)
    res = Result(
        times=times,
        steps=np.asarray(steps, dtype=np.int64),
        samples={b.key: np.asarray(samples[b.key], float).reshape(n, -1) for b in sim.observables},
        state=state,
    )
    return sim._summary(res, wall)
