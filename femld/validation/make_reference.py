"""Committed OpenSees reference for the femld - OpenSees comparison (``tests/test_opensees.py``).

The OpenSees side of every comparison the tests make is solved once here and written to
``tests/data/opensees_reference.json`` (displacements ``U`` in femld's node order, plate force
``F``, load steps taken, mesh size, with the openseespy version and the date).  The tests compare
femld's current results against that file, so the independent check runs where openseespy
cannot load, and they check that a live OpenSees run still reproduces it where openseespy loads,
so the file cannot go stale unnoticed.

Regenerate it (after a change to the networks, the meshing or the OpenSees export) with::

    make opensees-reference
    # or: python -m femld.validation.make_reference --out tests/data/opensees_reference.json

The networks:

* ``braced``: :func:`braced_frame`, a hand-made welded frame with a diagonal;
* ``mikado``: :func:`mikado_network`, a random Mikado network of the paper's actin.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..model import Model
from ..networks.shear import sheared
from ..scene import Filament, Material, ModelSpec
from .opensees import opensees_shear, require_opensees

__all__ = [
    "Case",
    "Reference",
    "CASES",
    "NETWORKS",
    "DEFAULT_OUT",
    "braced_frame",
    "mikado_network",
    "network",
    "mesh_size",
    "compute_reference",
    "write_reference",
    "load_reference",
    "main",
]

DEFAULT_OUT = Path("tests") / "data" / "opensees_reference.json"


# -- networks -------------------------------------------------------------------------------------
def braced_frame(h: float, frame: str = "corotational", plate: str = "clamp") -> ModelSpec:
    """The hand-made braced frame.

    Two verticals (x = 0, 1), a horizontal at y = 1/2 welded to both, and a diagonal from
    (0, 0) to (1, 1) welded to the horizontal at the centre (its corner ends sit on the clamped
    bottom and on the plate, so they are not welded to the verticals).

    Parameters
    ----------
    h : float
        Element size.
    frame : {"corotational", "fixed"}
        femld's element frame (``element_options.frame``).
    plate : {"clamp", "hinge"}
        How the shear plate holds the filament ends.

    Returns
    -------
    ModelSpec
    """
    mat = Material(EI=1.0, EA=1e3)
    pts = {
        "left": [[0, 0], [0, 0.5], [0, 1]],
        "right": [[1, 0], [1, 0.5], [1, 1]],
        "mid": [[0, 0.5], [0.5, 0.5], [1, 0.5]],
        "diag": [[0, 0], [0.5, 0.5], [1, 1]],
    }
    fils = [Filament(id=k, points=p, element_size=h, material=mat) for k, p in pts.items()]
    v = {f.id: f.vertex_nodes() for f in fils}
    links = [
        [["left", v["left"][1]], ["mid", "start"]],
        [["right", v["right"][1]], ["mid", "end"]],
        [["mid", v["mid"][1]], ["diag", v["diag"][1]]],
    ]
    return ModelSpec(
        filaments=fils,
        crosslinks=[{"type": "rigid", "nodes": n} for n in links],
        element_options={"frame": frame},
        shear={"plate": plate},
    )


def mikado_network(h: float, frame: str = "corotational") -> ModelSpec:
    """A random Mikado network of the paper's actin.

    About 40 filaments and 75 crosslinks, ``EI = 100``, ``EA = 1e6`` in units of ``kT`` and
    ``L``, in a ``2 L x 2 L`` box (seed 1).

    Parameters
    ----------
    h : float
        Element size.
    frame : {"corotational", "fixed"}
        femld's element frame (``element_options.frame``).

    Returns
    -------
    ModelSpec
    """
    from ..networks import mikado

    return mikado(40, box=(2, 2), seed=1, element_size=h, element_options={"frame": frame})


NETWORKS: dict[str, Callable[..., ModelSpec]] = {"braced": braced_frame, "mikado": mikado_network}


def network(net: str, h: float, frame: str = "corotational", plate: str = "clamp") -> ModelSpec:
    """The network ``net`` (a key of :data:`NETWORKS`) meshed with element size ``h``.

    ``plate`` applies to the braced frame only; the Mikado network keeps its default clamp.
    """
    kw = {"plate": plate} if net == "braced" else {}
    return NETWORKS[net](h, frame, **kw)


# -- cases ----------------------------------------------------------------------------------------
class Case(NamedTuple):
    """One OpenSees solve the tests compare against."""

    network: str
    h: float
    transformation: str
    gamma: float
    plate: str = "clamp"

    def __str__(self) -> str:
        return (
            f"{self.network} h={self.h:g} {self.transformation} gamma={self.gamma:g} "
            f"plate={self.plate}"
        )


# every OpenSees solve of tests/test_opensees.py: the linear response at gamma = 1e-3, and the
# co-rotational one at 10 % on the fine meshes and on the braced frame's h-refinement pair
CASES: tuple[Case, ...] = (
    Case("braced", 0.125, "Linear", 1e-3, "clamp"),
    Case("braced", 0.125, "Linear", 1e-3, "hinge"),
    Case("mikado", 0.1, "Linear", 1e-3, "clamp"),
    Case("braced", 1 / 32, "Corotational", 0.1),
    Case("mikado", 1 / 32, "Corotational", 0.1),
    Case("braced", 1 / 8, "Corotational", 0.1),
    Case("braced", 1 / 16, "Corotational", 0.1),
)


def mesh_size(spec: ModelSpec, gamma: float) -> tuple[int, int]:
    """``(n_nodes, n_elements)`` of femld's mesh of ``spec`` sheared to ``gamma``."""
    model = Model.from_spec(sheared(spec, gamma))
    return len(model.X), len(model.element_nodes)


def compute_reference(cases: Sequence[Case] = CASES) -> dict:
    """Solve ``cases`` with OpenSees; the JSON-ready reference document.

    Raises
    ------
    OpenSeesUnavailable
        Where openseespy is not installed or cannot load.
    """
    ops = require_opensees()
    out = []
    for case in cases:
        spec = network(case.network, case.h, plate=case.plate)
        res = opensees_shear(spec, case.gamma, transformation=case.transformation)
        n_nodes, n_elements = mesh_size(spec, case.gamma)
        out.append(
            {
                **case._asdict(),
                "n_nodes": n_nodes,
                "n_elements": n_elements,
                "n_steps": res.n_steps,
                "F": res.F,
                "U": res.U.tolist(),
            }
        )
    return {
        "description": (
            "OpenSees solutions of the femld simple-shear comparisons in tests/test_opensees.py "
            "(femld.validation.make_reference); U: nodal (u_x, u_y, theta) in femld's node "
            "order, F: x-force of the plate on the network"
        ),
        "generator": "python -m femld.validation.make_reference",
        "openseespy": importlib.metadata.version("openseespy"),
        "opensees": str(ops.version()) if hasattr(ops, "version") else None,
        "femld": importlib.metadata.version("femld"),
        "date": dt.date.today().isoformat(),
        "cases": out,
    }


def write_reference(doc: dict, path: str | Path) -> Path:
    """Write ``doc`` as JSON, one displacement row per line (readable diffs), exact floats."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = {k: v for k, v in doc.items() if k != "cases"}
    lines = ["{"]
    lines += [f"  {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    lines.append('  "cases": [')
    for i, case in enumerate(doc["cases"]):
        lines.append("    {")
        lines += [f"      {json.dumps(k)}: {json.dumps(v)}," for k, v in case.items() if k != "U"]
        rows = ",\n".join(f"        {json.dumps(r)}" for r in case["U"])
        lines.append(f'      "U": [\n{rows}\n      ]')
        lines.append("    }" + ("," if i < len(doc["cases"]) - 1 else ""))
    lines += ["  ]", "}", ""]
    path.write_text("\n".join(lines))
    return path


class Reference(NamedTuple):
    """One committed OpenSees solution (the fields of :class:`OpenSeesResult` the tests use)."""

    U: np.ndarray
    F: float
    n_steps: int
    n_nodes: int
    n_elements: int


def load_reference(path: str | Path) -> tuple[dict, dict[Case, Reference]]:
    """The reference file's header (version, date, ...) and its solutions by :class:`Case`."""
    doc = json.loads(Path(path).read_text())
    refs = {}
    for c in doc["cases"]:
        case = Case(c["network"], float(c["h"]), c["transformation"], float(c["gamma"]), c["plate"])
        refs[case] = Reference(
            np.asarray(c["U"], float), float(c["F"]), c["n_steps"], c["n_nodes"], c["n_elements"]
        )
    return {k: v for k, v in doc.items() if k != "cases"}, refs


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: solve :data:`CASES` with OpenSees and write the reference file."""
    ap = argparse.ArgumentParser(
        prog="python -m femld.validation.make_reference",
        description="Write the committed OpenSees reference of tests/test_opensees.py.",
    )
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"default {DEFAULT_OUT}")
    args = ap.parse_args(argv)
    try:
        doc = compute_reference()
    except ImportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    path = write_reference(doc, args.out)
    print(f"{path}: {len(doc['cases'])} cases, openseespy {doc['openseespy']}, {doc['date']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
