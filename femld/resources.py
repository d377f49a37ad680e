"""Memory preflight: refuse a run that would not fit before anything large is allocated.

:func:`run_memory` estimates what a run holds at its peak:

ensemble state
    ``B x (STATE_COPIES n_red + FULL_COPIES n_full)`` floats: the state and the arrays a step
    makes of the same size (new state, residual, right-hand side, increment, random numbers) and
    the full displacement the observables read;
samples
    ``SAMPLE_COPIES x n_samples x B x n_obs`` floats, ``n_samples = n_steps // sample_every + 1``
    (kept for the summary, then stacked once);
step matrices
    the integrator's own arrays (already allocated when it was built) and, for the per-member
    dense tangents of ``implicit`` and ``metropolis`` on extensible models, ``B x n^2`` floats
    several times over.

:func:`check_run_memory` raises :class:`~femld.model.ModelError` naming the scene field to change
when the estimate exceeds the memory available (``MemAvailable`` of ``/proc/meminfo``, else the
free physical pages from ``os.sysconf``), so ``femld run`` and ``femld validate`` refuse it with
exit code 2 instead of a ``MemoryError`` halfway through.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import ModelError

__all__ = ["MemoryEstimate", "available_memory", "run_memory", "check_run_memory", "fmt_bytes"]

STATE_COPIES = 8
FULL_COPIES = 2
SAMPLE_COPIES = 2
TANGENT_COPIES = 3


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation, or None where it cannot be told."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def fmt_bytes(n: float) -> str:
    """``1.5 GiB``-style size."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


@dataclass(frozen=True)
class MemoryEstimate:
    """Peak memory of a run by part, in bytes."""

    state: float
    samples: float
    matrices: float
    n_samples: int
    #: part of ``matrices``: per-member dense tangents (B x n^2 floats, several copies)
    tangents: float = 0.0

    @property
    def total(self) -> float:
        return self.state + self.samples + self.matrices


def _integrator_bytes(integ) -> float:
    total = 0.0
    for v in vars(integ).values():
        if isinstance(v, np.ndarray):
            total += v.nbytes
        elif sp.issparse(v):
            total += v.data.nbytes * 2
    return total


def run_memory(model, integrator, run, n_observables: int) -> MemoryEstimate:
    """Estimated peak memory of ``run`` (:class:`~femld.scene.RunSpec`) with ``integrator``."""
    B = int(run.ensemble)
    n, nf = model.n_red, model.n_full
    n_random = int(integrator.n_random or 0)
    state = 8.0 * B * (STATE_COPIES * n + FULL_COPIES * nf + n_random)
    n_steps = max(1, int(round(run.t_end / integrator.dt)))
    n_samples = n_steps // run.sample_every + 1
    samples = 8.0 * SAMPLE_COPIES * n_samples * B * max(n_observables, 0)
    matrices = _integrator_bytes(integrator)
    tangents = 8.0 * TANGENT_COPIES * B * n * n if integrator.per_member_tangents() else 0.0
    return MemoryEstimate(state, samples, matrices + tangents, n_samples, tangents)


def check_run_memory(model, integrator, run, n_observables: int) -> MemoryEstimate:
    """Raise :class:`~femld.model.ModelError` when the run would not fit in the memory
    available; returns the estimate otherwise."""
    est = run_memory(model, integrator, run, n_observables)
    avail = available_memory()
    if avail is None or est.total <= avail:
        return est
    B, n = run.ensemble, model.n_red
    parts = [
        f"ensemble state {fmt_bytes(est.state)} ({B:.3g} members x {n} free DOFs, several copies)",
        f"samples {fmt_bytes(est.samples)} ({est.n_samples:.3g} samples x {B:.3g} members x "
        f"{n_observables} observable(s))",
        f"step matrices {fmt_bytes(est.matrices)}",
    ]
    fixed = est.matrices - est.tangents  # the integrator's own arrays: independent of B
    per_member = (est.state + est.samples + est.tangents) / max(B, 1)
    fit = max(int((avail - fixed) / max(per_member, 1.0)), 0)
    if est.state + est.matrices > avail or est.samples <= est.state + est.matrices:
        fix = (
            f"lower run.ensemble (now {B}) to at most about {fit}"
            if fit >= 1
            else "the model alone does not fit: use a coarser mesh"
        )
        fix += "; run more members as separate runs or sweep replicas (femld sweep, replicas: N)"
        advice = integrator.memory_advice()
        if est.tangents > 0.5 * est.total and advice:
            fix += f", or {advice}"
    else:
        factor = int(np.ceil(est.samples / max(avail - est.state - est.matrices, 1.0)))
        fix = (
            f"raise run.sample_every (now {run.sample_every}) to at least "
            f"{run.sample_every * max(factor, 2)}, shorten run.t_end, or lower run.ensemble "
            f"(now {B}) to at most about {fit}"
        )
    raise ModelError(
        f"run: the run would need about {fmt_bytes(est.total)} of memory ("
        + "; ".join(parts)
        + f") but {fmt_bytes(avail)} is available; {fix}"
    )
