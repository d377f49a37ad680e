"""Shared set-up of the network examples (Figs. 5-10): the paper's network and run settings.

Reduced units: lengths in the mesh size ``L``, energies in ``kT``, ``xi = 1``.  The network is
``femld.networks.paper.paper_network``: a ``3L x 3L`` Mikado network of 20 filaments of
length ``2.5 L``, co-rotational beams of size <= 0.3 L, 139 elements.  Thermal levels run
``t* = 8`` (as in the paper) with 4 ensemble members and the exact sampler (``metropolis`` at
the paper's dt, :func:`~femld.networks.paper.paper_scene`); the step count sets the run length
(``--quick`` and ``--smoke`` use fewer steps and strain levels).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from femld.networks.paper import paper_network, paper_scene

__all__ = ["mode_parser", "settings", "save_figure", "paper_network", "paper_scene", "STRAINS"]

#: the paper's strain range of Fig. 7, 15 log-spaced levels
STRAINS = [float(g) for g in np.geomspace(1e-4, 0.5, 15)]


def mode_parser(doc: str, out: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer levels and steps (a minute)")
    ap.add_argument("--smoke", action="store_true", help="seconds-long check that it runs")
    ap.add_argument("--out", default=out, help="PNG path")
    return ap


def settings(args) -> dict:
    """Strain levels, steps per level and ensemble size for the chosen mode."""
    if args.smoke:
        return {"strains": [1e-4, 1e-2, 0.2], "steps": 40, "ensemble": 2}
    if args.quick:
        return {"strains": STRAINS[::2], "steps": 200, "ensemble": 4}
    return {"strains": STRAINS, "steps": 400, "ensemble": 4}


def save_figure(fig, out: str) -> Path:
    """Lay out ``fig``, write it to ``out`` (creating the folder) and return the path."""
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    return path
