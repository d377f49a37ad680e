"""Scene builders and run helpers shared by the tests."""

from __future__ import annotations

import numpy as np

from femld.reporters.base import Reporter


def filament_scene(
    n=10,
    EI=100.0,
    bcs=("hinge", "hinge"),
    noise="element",
    bath=True,
    loads=(),
    dt=None,
    t_end=1e-4,
    burn_in=0.0,
    ensemble=1,
    seed=1,
    sample_every=10,
    observe=("midpoint_w2",),
    points=((0.0, 0.0), (1.0, 0.0)),
    EA=None,
    xi_axial=0.0,
    integrator="euler-maruyama",
):
    """Scene dictionary of one filament with supports at both ends (None = free end)."""
    sup = []
    for at, t in zip(("start", "end"), bcs, strict=True):
        if t is not None:
            sup.append({"type": t, "filament": "f1", "at": at})
    mat = {"EI": EI} if EA is None else {"EI": EI, "EA": EA}
    d = {
        "model": {
            "dimension": len(points[0]),
            "element": "beam2d" if len(points[0]) == 2 else "beam3d",
            "filaments": [
                {"id": "f1", "points": [list(p) for p in points], "n_elements": n, "material": mat}
            ],
            "supports": sup,
            "loads": list(loads),
        },
        "observe": list(observe),
    }
    if bath:
        d["model"]["bath"] = {"kT": 1.0, "xi": 1.0, "xi_axial": xi_axial, "noise": noise}
    if dt is not None:
        d["integrator"] = {"type": integrator, "dt": dt}
        d["run"] = {
            "t_end": t_end,
            "burn_in": burn_in,
            "sample_every": sample_every,
            "ensemble": ensemble,
            "seed": seed,
        }
    return d


def copy_state(s):
    """An independent copy of a State (its random stream included)."""
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = s.rng.bit_generator.state
    acc = None if s.accepted is None else s.accepted.copy()
    return type(s)(q=s.q.copy(), t=s.t, step=s.step, rng=rng, accepted=acc, extra=dict(s.extra))


class Crash(Exception):
    """Raised by :class:`CrashAt` (a run killed at a given step)."""


class CrashAt(Reporter):
    """A reporter that kills the run at ``step`` (checkpoint-resume tests)."""

    def __init__(self, step):
        super().__init__(every=step)
        self.step = step

    def report(self, sim, snap):
        if snap.step == self.step:
            raise Crash


def small_thermal_cell():
    """A thermal periodic Mikado cell (9 filaments of 2.5 L in a 2 L cell, F-ATP-actin at
    120 nm, kT = 1, consistent noise): stiff, with drag-free axial DOFs."""
    from femld.networks import mikado
    from femld.networks.paper import paper_material
    from femld.scene import ThermalBath

    return mikado(
        9,
        length=2.5,
        box=(2.0, 2.0),
        seed=1,
        element_size=0.3,
        periodic=True,
        material=paper_material("ATP-120nm"),
        bath=ThermalBath(kT=1.0, xi=1.0, noise="consistent"),
    )
