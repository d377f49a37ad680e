"""ParaView output: one ``.vtu`` file per frame (meshio) and a ``.pvd`` collection file.

Every frame is the deformed mesh of one ensemble member (``member``, default 0):

points
    deformed node positions ``X + u`` (3 coordinates; ``z = 0`` for 2D models);
cells
    one VTK ``line`` per element;
point data ``displacement``
    node translation ``u`` (3 components), so ``points - displacement`` is the reference mesh
    and ParaView's *Warp By Vector* with a negative factor undoes the deformation;
cell data
    ``axial_force``: ``-EA eps`` of the element (the sign convention of the ``axial_force``
    observable: positive in compression), 0 on linear (inextensible) models;
    ``curvature``: the element's mean curvature from its end rotations,
    ``(theta_2 - theta_1) / dx`` (signed, counter-clockwise positive) in 2D and
    ``|(theta_2 - theta_1)_perp| / dx`` (magnitude of the bending part) in 3D; this is exact for
    the cubic Hermite deflection (``int w'' dx = w'(dx) - w'(0)``);
    ``filament_id``: index of the element's filament in ``model.filaments`` (the ``.pvd`` file
    lists the names).

The ``.pvd`` file (written here, not by meshio) lists the frames with ``timestep`` = simulated
time, so ParaView plays them as a time series.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .base import Reporter, Snapshot

__all__ = [
    "translation_index",
    "node_positions",
    "element_fields",
    "write_vtu_frame",
    "write_pvd",
    "export_frames",
    "VtuReporter",
]


def translation_index(model, nodes=None) -> np.ndarray:
    """Indices into the full DOF vector of the translations of ``nodes``: (n_nodes, dim)."""
    nodes = np.arange(len(model.X)) if nodes is None else np.asarray(nodes)
    trans = np.asarray(model.elements.translation_dofs)
    return nodes[:, None] * model.node_dofs + trans[None, :]


def node_positions(model, x: np.ndarray, nodes=None) -> np.ndarray:
    """Deformed positions ``X + u`` of ``nodes`` for full displacements ``x`` (..., n_full)."""
    nodes = np.arange(len(model.X)) if nodes is None else np.asarray(nodes)
    return model.X[nodes] + x[..., translation_index(model, nodes)]


def element_fields(model, x: np.ndarray) -> dict[str, np.ndarray]:
    """Per-element ``axial_force`` and ``curvature`` for full displacements ``x`` (..., n_full)."""
    el = model.elements
    nd = model.node_dofs
    rot = np.asarray(el.rotation_dofs)
    en = model.element_nodes
    theta = x[..., en[:, :, None] * nd + rot[None, None, :]]  # (..., n_el, 2, n_rot)
    d = theta[..., 1, :] - theta[..., 0, :]
    if model.dimension == 2:
        curv = d[..., 0] / el.length
    else:
        t = el.tangent
        perp = d - np.einsum("...ei,ei->...e", d, t)[..., None] * t
        curv = np.linalg.norm(perp, axis=-1) / el.length
    if model.linear:
        force = np.zeros(x.shape[:-1] + (el.n_el,))
    else:
        force = -el.EA * el.axial_strain(model.element_dofs(x))
    return {"axial_force": force, "curvature": curv}


def _filament_of_element(model) -> np.ndarray:
    out = np.zeros(model.n_elements, np.int32)
    for i, m in enumerate(model.filaments):
        out[m.elements] = i
    return out


def _pad3(a: np.ndarray) -> np.ndarray:
    if a.shape[-1] == 3:
        return a
    return np.concatenate([a, np.zeros(a.shape[:-1] + (3 - a.shape[-1],))], axis=-1)


def write_vtu_frame(model, x: np.ndarray, path: str | Path) -> Path:
    """Write one member's full displacement ``x`` (n_full,) as a ``.vtu`` file."""
    import meshio

    x = np.asarray(x, float)
    u = x[translation_index(model)]
    fields = element_fields(model, x)
    points, cells, disp = _pad3(model.X + u), np.asarray(model.element_nodes, np.int64), u
    if model.periodic is not None:
        # periodic cell: each element gets its own two points, its first end folded into the
        # cell and the second one following along the chord (no line spans the whole cell)
        ends = model.element_end_positions(x)  # (n_el, 2, dim)
        first = model.wrap(ends[:, 0])
        shift = first - ends[:, 0]
        pts = (ends + shift[:, None, :]).reshape(-1, model.dimension)
        points = _pad3(pts)
        cells = np.arange(2 * model.n_elements, dtype=np.int64).reshape(-1, 2)
        disp = u[model.element_nodes].reshape(-1, model.dimension)
    mesh = meshio.Mesh(
        points=points,
        cells=[("line", cells)],
        point_data={"displacement": _pad3(disp)},
        cell_data={
            "axial_force": [fields["axial_force"]],
            "curvature": [fields["curvature"]],
            "filament_id": [_filament_of_element(model)],
        },
    )
    path = Path(path)
    meshio.write(path, mesh, file_format="vtu")
    return path


def write_pvd(path: str | Path, entries: list[tuple[float, str]], filaments=()) -> Path:
    """Write a ParaView collection file: ``entries`` = (time, file name relative to ``path``)."""
    path = Path(path)
    lines = ['<?xml version="1.0"?>']
    if filaments:
        names = ", ".join(f"{i} = {f}" for i, f in enumerate(filaments)).replace("--", "- -")
        lines.append(f"<!-- filament_id: {names} -->")
    lines += [
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for t, name in entries:
        lines.append(
            f'    <DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(name)}/>'
        )
    lines += ["  </Collection>", "</VTKFile>", ""]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path


def export_frames(model, steps, times, q, out_dir, member: int = 0, name: str = "frames") -> Path:
    """Write ``out_dir/name_<step>.vtu`` for every frame and ``out_dir/name.pvd``.

    ``q`` has shape (n_frames, B, n_red); ``member`` picks the ensemble member.
    Returns the path of the ``.pvd`` file.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    q = np.asarray(q)
    if not 0 <= member < q.shape[1]:
        raise ValueError(f"member {member} is out of range; the recording has {q.shape[1]} members")
    width = max(6, len(str(int(np.max(steps)) if len(steps) else 0)))
    entries = []
    for step, t, qi in zip(steps, times, q, strict=True):
        fname = f"{name}_{int(step):0{width}d}.vtu"
        write_vtu_frame(model, model.full(qi[member]), out / fname)
        entries.append((float(t), fname))
    return write_pvd(out / f"{name}.pvd", entries, [m.id for m in model.filaments])


class VtuReporter(Reporter):
    """Write ``.vtu`` frames of one ensemble member while the simulation runs.

    The ``.pvd`` collection is rewritten (atomically) after every frame, so it is valid when the
    run is interrupted.
    """

    def __init__(self, out_dir, every: int = 100, member: int = 0, name: str = "frames"):
        super().__init__(every)
        self.out = Path(out_dir)
        self.member = int(member)
        self.name = name
        self.entries: list[tuple[float, str]] = []
        self._last = None

    def start(self, sim, state) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        if not 0 <= self.member < state.q.shape[0]:
            raise ValueError(
                f"VtuReporter member {self.member} is out of range (ensemble {state.q.shape[0]})"
            )
        self._ids = [m.id for m in sim.model.filaments]

    def report(self, sim, snap: Snapshot) -> None:
        if self._last == snap.step:
            return
        self._last = snap.step
        fname = f"{self.name}_{snap.step:09d}.vtu"
        write_vtu_frame(sim.model, snap.x[self.member], self.out / fname)
        self.entries.append((snap.t, fname))
        write_pvd(self.out / f"{self.name}.pvd", self.entries, self._ids)
