"""Sweep specifications: a base scene, the fields to vary and how many replicas per point.

A sweep file is a mapping::

    scene: base.yaml          # path relative to the sweep file, or an inline scene mapping
    vary:                     # grid over all listed values (``zip: true`` pairs them instead)
      model.filaments.0.material.EI: [50.0, 100.0]
      run.seed: [1, 2]
    replicas: 2               # independent replicas per point (default 1)
    layout: auto              # auto | fold | split: where replicas run (see below)

Any scene field can be varied by its dotted path, list entries by their index
(``model.supports.1.displacement``); a value may itself be a list.  Every path is checked
against the base scene (with its defaults filled in) and every point is validated as a whole
scene, so a bad spec fails before anything runs, with a :class:`~femld.scene.SceneError` naming
the path.

Points are numbered in the order of the grid (the last path varies fastest, like
``itertools.product``) or of the zipped lists.

Replicas and their random streams
---------------------------------
Replica ``r`` of a point draws from ``SeedSequence(point_seed).spawn(replicas)[r]`` where
``point_seed`` is the point's ``run.seed`` (after the vary is applied; a sweep that does not vary
``run.seed`` gives every point the same streams, i.e. common random numbers along the curve).
Each replica runs ``run.ensemble`` members, so a point has ``replicas * run.ensemble`` members;
its mean and standard error combine all of them (``sem = std(member time averages) /
sqrt(members)``, as in :func:`femld.simulation.summarize`).

:func:`plan_tasks` decides how a point's replicas are grouped into tasks.  With
``layout: auto`` (the default) as many consecutive replicas as fit are *folded* into the
ensemble axis of one state array (one task): a group holds at most
:data:`FOLD_MAX_WIDTH` member-elements (``replicas_in_group * ensemble * n_elements``, where
vectorisation over members stops paying) and at most :data:`TASK_MAX_COST` element-steps (so one
task stays a few minutes long and a lost worker loses little).  Small models therefore run one
task per point; expensive points are *split* into several tasks.  ``layout: fold`` forces one
task per point, ``layout: split`` one task per replica.  The rule looks at the scene only, never
at the backend or the number of workers, and a folded group draws each replica's noise from that
replica's own stream, so the grouping changes nothing but rounding in the last bits.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveInt, ValidationError

from ..errors import SceneError
from ..scene import Scene, load_yaml

__all__ = [
    "FOLD_MAX_WIDTH",
    "TASK_MAX_COST",
    "Point",
    "Sweep",
    "SweepSpec",
    "TaskPlan",
    "check_path",
    "expand",
    "fingerprint",
    "group_size",
    "load_spec",
    "plan_tasks",
    "set_path",
]

#: most member-elements (replicas x ensemble x elements) folded into one state array
FOLD_MAX_WIDTH = 4096
#: most element-steps (members x elements x steps) in one task before replicas are split
TASK_MAX_COST = 2e9


class SweepSpec(BaseModel):
    """The parsed sweep file (before the base scene is resolved)."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    scene: str | dict[str, Any]
    vary: dict[str, list[Any]] = Field(default_factory=dict)
    zip_: bool = Field(False, alias="zip")
    replicas: PositiveInt = 1
    layout: Literal["auto", "fold", "split"] = "auto"


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its index, the varied values and the full scene (plain data)."""

    index: int
    values: dict[str, Any]
    scene: dict[str, Any]
    seed: int
    replicas: int
    fingerprint: str

    @property
    def n_elements(self) -> int:
        from ..scene import Filament

        return sum(
            Filament.model_validate(f).total_elements for f in self.scene["model"]["filaments"]
        )

    @property
    def ensemble(self) -> int:
        return int(self.scene["run"]["ensemble"])

    @property
    def n_steps(self) -> int:
        return max(1, int(round(self.scene["run"]["t_end"] / self.scene["integrator"]["dt"])))


@dataclass(frozen=True)
class TaskPlan:
    """Replicas ``first .. first + count - 1`` of point ``index``, run as one state array."""

    index: int
    first: int
    count: int

    @property
    def key(self) -> str:
        return f"{self.index}.{self.first}-{self.first + self.count - 1}"


@dataclass
class Sweep:
    """A resolved sweep: the spec, the base scene and its points."""

    spec: SweepSpec
    base: dict[str, Any]
    points: list[Point]
    source: str = "<inline>"
    paths: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "scene": self.base,
            "vary": self.spec.vary,
            "zip": self.spec.zip_,
            "replicas": self.spec.replicas,
            "layout": self.spec.layout,
            "n_points": len(self.points),
        }


# -- loading ---------------------------------------------------------------------------------------
def _invalid(prefix: str, err: ValidationError) -> SceneError:
    from ..errors import format_validation_error

    return SceneError(f"{prefix}: {format_validation_error(err)}")


def _read_spec(spec_or_path, base_dir: Path | None) -> tuple[dict[str, Any], Path, str]:
    if isinstance(spec_or_path, SweepSpec):
        return spec_or_path.model_dump(by_alias=True), base_dir or Path.cwd(), "<inline>"
    if isinstance(spec_or_path, dict):
        return dict(spec_or_path), base_dir or Path.cwd(), "<inline>"
    if isinstance(spec_or_path, str) and "\n" in spec_or_path:
        data = load_yaml(spec_or_path, "sweep text")
        where, source = base_dir or Path.cwd(), "<text>"
    else:
        p = Path(spec_or_path)
        if not p.is_file():
            raise SceneError(f"sweep file {str(p)!r} does not exist")
        data = load_yaml(p.read_text(), f"sweep file {str(p)!r}")
        where, source = p.resolve().parent, str(p)
    if not isinstance(data, dict):
        raise SceneError(
            "a sweep file must be a mapping with 'scene', 'vary' and optionally 'replicas', "
            "'zip' and 'layout'"
        )
    return data, where, source


def _base_scene(scene, where: Path) -> tuple[Scene, str]:
    if isinstance(scene, Scene):
        return scene, "<Scene>"
    if isinstance(scene, str):
        p = Path(scene)
        p = p if p.is_absolute() else where / p
        if not p.is_file():
            raise SceneError(f"sweep: base scene file {str(p)!r} does not exist")
        try:
            return Scene.from_yaml(p), str(p)
        except ValidationError as e:
            raise _invalid(f"base scene {str(p)!r}", e) from None
    if isinstance(scene, dict):
        try:
            return Scene.model_validate(scene), "<inline>"
        except ValidationError as e:
            raise _invalid("sweep: inline scene", e) from None
    raise SceneError("sweep: 'scene' must be a scene file path or a scene mapping")


def load_spec(spec_or_path, base_dir: str | Path | None = None) -> Sweep:
    """Parse and check a sweep (file path, YAML text, mapping or :class:`SweepSpec`).

    Relative scene paths are resolved against the sweep file's folder (``base_dir`` or the
    working directory for a mapping).  Raises :class:`SceneError` naming the bad path or value.
    """
    base_dir = Path(base_dir) if base_dir is not None else None
    data, where, source = _read_spec(spec_or_path, base_dir)
    if "scene" not in data:
        raise SceneError("sweep: missing 'scene' (a base scene file path or an inline mapping)")
    scene_obj = data["scene"]
    data = {**data, "scene": scene_obj.to_dict() if isinstance(scene_obj, Scene) else scene_obj}
    vary = data.get("vary")
    if vary is None:
        data["vary"] = {}
    elif not isinstance(vary, dict):
        raise SceneError("sweep: 'vary' must map dotted scene paths to lists of values")
    else:
        for path, vals in vary.items():
            if not isinstance(path, str):
                raise SceneError(f"sweep: vary key {path!r} must be a dotted path string")
            if not isinstance(vals, list):
                raise SceneError(
                    f"vary {path!r}: give a list of values (e.g. [{vals!r}]), not a single value"
                )
            if not vals:
                raise SceneError(f"vary {path!r}: the list of values is empty; give at least one")
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as e:
        from ..errors import format_validation_error

        msg = format_validation_error(e).removeprefix("invalid scene: ")
        raise SceneError(f"invalid sweep spec: {msg}") from None
    base, _ = _base_scene(scene_obj, where)
    for section, example in (
        ("integrator", "integrator: {type: euler-maruyama, dt: 1.0e-9}"),
        ("run", "run: {t_end: 1.0e-3, ensemble: 4, seed: 1}"),
    ):
        if getattr(base, section) is None:
            raise SceneError(
                f"sweep: the base scene has no '{section}' section; add e.g. `{example}`"
            )
    full = base.model_dump(mode="json")
    for path in spec.vary:
        check_path(full, path)
    points = expand(spec, full)
    return Sweep(
        spec=spec, base=base.to_dict(), points=points, source=source, paths=list(spec.vary)
    )


# -- dotted paths ----------------------------------------------------------------------------------
#: mappings that take keys the base scene does not show (integrator options, element options)
_OPEN = {("integrator",), ("model", "element_options")}


def _split(path: str) -> list[str]:
    """``model.filaments.0.material.EI`` or, as femld's messages write it,
    ``model.filaments[0].material.EI``: the same path."""
    parts = re.sub(r"\[(\d+)\]", r".\1", path).split(".")
    if not path or any(p == "" for p in parts):
        raise SceneError(
            f"vary {path!r}: not a dotted path like model.filaments.0.material.EI (or "
            "model.filaments[0].material.EI)"
        )
    return parts


def check_path(full: dict[str, Any], path: str) -> None:
    """Raise :class:`SceneError` unless ``path`` names a field of the (fully dumped) scene."""
    parts = _split(path)
    node: Any = full
    where: list[str] = []
    for i, p in enumerate(parts):
        here = ".".join(where) or "the scene"
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not p.isdigit():
                raise SceneError(
                    f"vary {path!r}: {here} is a list; index it with a number "
                    f"0..{len(node) - 1}, not {p!r}"
                )
            k = int(p)
            if k >= len(node):
                raise SceneError(
                    f"vary {path!r}: {here} has {len(node)} entries (indices 0..{len(node) - 1}); "
                    f"index {k} is out of range"
                )
            node = node[k]
        elif isinstance(node, dict):
            if p not in node:
                if last and tuple(where) in _OPEN:
                    return
                raise SceneError(
                    f"vary {path!r}: {here} has no field {p!r}; its fields are "
                    f"{', '.join(sorted(map(str, node)))}"
                )
            node = node[p]
        elif node is None:
            raise SceneError(
                f"vary {path!r}: {here} is not set in the base scene; give it there first"
            )
        else:
            raise SceneError(
                f"vary {path!r}: {here} is a single value ({node!r}), it has no field {p!r}"
            )
        where.append(p)


def set_path(d: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` (dotted, list indices as numbers) in the nested mapping ``d`` in place."""
    parts = _split(path)
    node: Any = d
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


# -- expansion -------------------------------------------------------------------------------------
def fingerprint(scene: dict[str, Any], replicas: int) -> str:
    """Identity of a point's work: its scene and replica count (what its results depend on)."""
    text = json.dumps({"scene": scene, "replicas": replicas}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _combos(spec: SweepSpec) -> list[dict[str, Any]]:
    paths = list(spec.vary)
    if not paths:
        return [{}]
    lists = [spec.vary[p] for p in paths]
    if spec.zip_:
        lens = {p: len(v) for p, v in zip(paths, lists, strict=True)}
        if len(set(lens.values())) > 1:
            desc = ", ".join(f"{p} has {n}" for p, n in lens.items())
            raise SceneError(f"vary with zip: true needs lists of equal length; {desc} values")
        rows = zip(*lists, strict=True)
    else:
        rows = itertools.product(*lists)
    return [dict(zip(paths, r, strict=True)) for r in rows]


def expand(spec: SweepSpec, full: dict[str, Any]) -> list[Point]:
    """The points of ``spec`` applied to the fully dumped base scene, each one validated."""
    points = []
    for i, values in enumerate(_combos(spec)):
        d = copy.deepcopy(full)
        for path, v in values.items():
            set_path(d, path, copy.deepcopy(v))
        try:
            scene = Scene.model_validate(d)
        except ValidationError as e:
            desc = ", ".join(f"{p} = {json.dumps(v)}" for p, v in values.items())
            raise _invalid(f"sweep point {i} ({desc})", e) from None
        sd = scene.to_dict()
        points.append(
            Point(
                index=i,
                values=values,
                scene=sd,
                seed=int(scene.run.seed),
                replicas=spec.replicas,
                fingerprint=fingerprint(sd, spec.replicas),
            )
        )
    return points


# -- task layout -----------------------------------------------------------------------------------
def group_size(point: Point, layout: str = "auto") -> int:
    """Replicas per task for ``point`` (see the module docstring for the rule)."""
    R = point.replicas
    if layout == "fold":
        return R
    if layout == "split":
        return 1
    width = point.ensemble * point.n_elements
    cost = width * point.n_steps
    g = min(R, max(1, FOLD_MAX_WIDTH // max(width, 1)))
    return int(min(g, max(1, int(TASK_MAX_COST // max(cost, 1)))))


def plan_tasks(point: Point, layout: str = "auto") -> list[TaskPlan]:
    """Consecutive replica groups of ``point``, as even as possible."""
    R = point.replicas
    g = group_size(point, layout)
    n = -(-R // g)
    sizes = [R // n + (1 if k < R % n else 0) for k in range(n)]
    out, first = [], 0
    for s in sizes:
        out.append(TaskPlan(point.index, first, s))
        first += s
    return out
