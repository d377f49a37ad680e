"""One thread policy for every run: how many BLAS threads a step, a static solve or a check may
use.

The rule (:func:`blas_threads`):

1. ``threads`` given by the caller (the command line's ``--threads N``), else
2. the environment variable ``FEMLD_THREADS`` (inherited by sweep worker processes), else
3. one thread for models up to :data:`SINGLE_THREAD_MAX_DOFS` free DOFs, and the BLAS
   library's own default above.

Why one thread for small models: their dense products and solves are far cheaper than the
threads' start-up and contention (1.7 ms against 12 ms per implicit step of a 309-DOF network
on 2 cores; ``femld rheology`` on a 142-DOF lattice took 68 s with two spinning BLAS threads on
a busy machine and 9.9 s with one).  :func:`limit` applies the rule around a block of work;
:class:`femld.simulation.Simulation`, :func:`femld.static.solve_static` and
:func:`femld.api.validate_scene` use it, so every command, the rheology and shear protocols and
the sweep workers run under it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from .errors import SceneError

__all__ = [
    "ENV",
    "SINGLE_THREAD_MAX_DOFS",
    "blas_threads",
    "limit",
    "parse_threads",
    "policy_line",
]

#: the environment variable that sets the BLAS thread count of every run
ENV = "FEMLD_THREADS"
#: without a setting, models up to this many free DOFs run BLAS on one thread
SINGLE_THREAD_MAX_DOFS = 4000


def parse_threads(text: str | int, where: str = ENV) -> int:
    """A thread count >= 1 from ``text``; :class:`SceneError` naming ``where`` otherwise."""
    try:
        n = int(str(text).strip())
    except ValueError:
        n = 0
    if n < 1:
        raise SceneError(f"{where} = {text!r}: give a whole number of threads >= 1, e.g. 1 or 4")
    return n


def blas_threads(n_dofs: int | None = None, threads: int | None = None) -> int | None:
    """The BLAS thread count for a model of ``n_dofs`` free DOFs (None: the library's default,
    no limit).  See the module docstring for the rule."""
    if threads is not None:
        return parse_threads(threads, "threads")
    env = os.environ.get(ENV, "").strip()
    if env:
        return parse_threads(env)
    if n_dofs is not None and n_dofs <= SINGLE_THREAD_MAX_DOFS:
        return 1
    return None


def policy_line(n_dofs: int | None = None, threads: int | None = None) -> str:
    """One line for ``femld validate``: the BLAS thread count and why."""
    n = blas_threads(n_dofs, threads)
    if threads is not None:
        why = "--threads"
    elif os.environ.get(ENV, "").strip():
        why = f"{ENV}={os.environ[ENV].strip()}"
    elif n == 1:
        why = f"{ENV} unset: one thread up to {SINGLE_THREAD_MAX_DOFS} free DOFs"
    else:
        why = f"{ENV} unset: above {SINGLE_THREAD_MAX_DOFS} free DOFs the BLAS default"
    return f"BLAS threads: {'library default' if n is None else n} ({why})"


@contextmanager
def limit(n_dofs: int | None = None, threads: int | None = None) -> Iterator[int | None]:
    """Run the block with :func:`blas_threads` BLAS threads (nothing changed where that is
    None); yields the count."""
    n = blas_threads(n_dofs, threads)
    if n is None:
        yield None
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=n, user_api="blas"):
        yield n
