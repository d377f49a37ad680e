"""Parameter sweeps: one base scene, fields varied by dotted path, replicas, any backend.

::

    from femld.sweep import sweep
    rows = sweep("examples/sweep_fig4.yaml", out="runs/fig4")   # DataFrame if pandas is there

or ``femld sweep SWEEP.yaml --out DIR [--workers N | --scheduler tcp://HOST:PORT |
--local-cluster N] [--resume] [--quiet]``.  See :mod:`femld.sweep.spec` for the sweep file and
the replica rule, :mod:`femld.sweep.backends` for where tasks run and
:mod:`femld.sweep.runner` for the files written.
"""

import sys
import types

from .backends import Backend, DaskBackend, InProcess, ProcessPool, make_backend
from .runner import SweepOutcome, combine, run_sweep, run_task, sweep
from .spec import Point, Sweep, SweepSpec, TaskPlan, expand, load_spec, plan_tasks

__all__ = [
    "sweep",
    "run_sweep",
    "run_task",
    "combine",
    "SweepOutcome",
    "SweepSpec",
    "Sweep",
    "Point",
    "TaskPlan",
    "load_spec",
    "expand",
    "plan_tasks",
    "Backend",
    "InProcess",
    "ProcessPool",
    "DaskBackend",
    "make_backend",
]


class _CallableModule(types.ModuleType):
    """Lets ``femld.sweep(...)`` call :func:`sweep` while ``femld.sweep.*`` stay submodules."""

    def __call__(self, *args, **kwargs):
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
