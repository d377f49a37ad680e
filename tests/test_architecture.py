"""The layering of the package: the import graph of femld (module- and function-level imports,
relative ones resolved) has no cycle, no library module imports the command line, the error
types come from ``femld.errors``, and long functions are the listed few."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import femld

ROOT = Path(femld.__file__).resolve().parent


def _modules() -> dict[str, tuple[Path, bool]]:
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = ["femld", *p.relative_to(ROOT).with_suffix("").parts]
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        mods[".".join(parts)] = (p, is_pkg)
    return mods


def import_graph() -> dict[str, set[str]]:
    """``module -> modules it imports`` over every femld module (each import statement
    anywhere in the file; ``from pkg import name`` counts as importing ``pkg.name`` when that
    is a module, else ``pkg``)."""
    mods = _modules()

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, (path, is_pkg) in mods.items():
        base = mod if is_pkg else mod.rpartition(".")[0]
        out: set[str | None] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                out.update(owner(a.name) for a in node.names if a.name.split(".")[0] == "femld")
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = base.split(".")
                    parts = parts[: len(parts) - (node.level - 1)]
                    target = ".".join(parts + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] != "femld":
                    continue
                for a in node.names:
                    full = f"{target}.{a.name}"
                    out.add(full if full in mods else owner(target))
        out.discard(None)
        out.discard(mod)
        graph[mod] = out  # type: ignore[assignment]
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_graph_sees_the_package():
    g = import_graph()
    assert "femld.cli" in g and "femld.errors" in g and "femld.recording.replay" in g
    assert "femld.scene" in g["femld.model"]  # relative imports are resolved
    assert "femld.registry" in g["femld.compile"]  # `from . import registry` is the module


def test_import_graph_is_acyclic():
    cycles = _cycles(import_graph())
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_library_module_imports_the_cli():
    offenders = {
        m: sorted(t for t in ts if t == "femld.cli" or t.startswith("femld.cli."))
        for m, ts in import_graph().items()
        if not (m == "femld.cli" or m.startswith("femld.cli."))
    }
    offenders = {m: ts for m, ts in offenders.items() if ts}
    assert not offenders, f"library modules importing the command line: {offenders}"


def test_errors_is_the_bottom_layer():
    g = import_graph()
    assert g["femld.errors"] == set()
    assert g["femld._version"] == set()
    # no module below the facade imports the facade
    assert not [m for m, ts in g.items() if "femld" in ts]


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]


ERROR_TYPES = {"SceneError", "ModelError", "StabilityError", "ConvergenceError"}


def test_error_types_are_imported_from_errors():
    """A module that raises or catches femld's error types imports them from the bottom layer,
    never through the module that re-exports them (``femld.model.ModelError``), so that it does
    not depend on the model, the scene or the integrators for an exception class."""
    offenders = []
    for p in ROOT.rglob("*.py"):
        for node in ast.parse(p.read_text(), str(p)).body:
            if not isinstance(node, ast.ImportFrom):
                continue
            target = node.module or ""
            if not (node.level or target.split(".")[0] == "femld") or target.endswith("errors"):
                continue
            names = {a.name for a in node.names} & ERROR_TYPES
            if names:
                offenders.append(
                    f"{p.relative_to(ROOT)}:{node.lineno} {sorted(names)} from {target}"
                )
    assert not offenders, "error types imported past femld.errors: " + "; ".join(offenders)


def test_only_the_simulation_steps_an_integrator():
    """Every run (rheology's drive, its burn-in and Green-Kubo included) goes through
    ``femld.simulation.Simulation``: no other library module calls an integrator's ``step``
    or ``advance``, so no private step loop misses the reporters, checkpoints, interrupts,
    thread policy or bounds."""
    offenders = []
    for p in ROOT.rglob("*.py"):
        rel = p.relative_to(ROOT).as_posix()
        if rel == "simulation.py" or rel.startswith("integrators/"):
            continue
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("step", "advance")
            ):
                offenders.append(f"{rel}:{node.lineno} .{node.func.attr}()")
    assert not offenders, "integrator steps outside Simulation: " + "; ".join(offenders)


#: functions longer than ``MAX_LINES``, each with the reason it is one function
LONG_FUNCTIONS = {
    ("networks/rheology.py", "oscillatory_moduli"): "option checks, then per frequency the "
    "step choice, the driven Simulation(s) and the cycle projection of one sweep",
    ("networks/shear.py", "strain_sweep"): "the continuation in gamma, athermal and thermal, "
    "with per-level bookkeeping of the table",
    ("networks/mikado.py", "mikado"): "the box generator: keyword validation with one message "
    "per option, then the lines-to-spec pipeline",
    ("networks/draw.py", "draw_network"): "one figure: network, supports, plate, legend",
    ("networks/draw.py", "draw_network_3d"): "one figure: projected network and legend",
    ("networks/random3d.py", "_network"): "the 3D lines-to-spec pipeline (contacts, graph, "
    "prune, spec)",
    ("networks/random3d.py", "random_network_3d"): "keyword validation with one message per "
    "option, then the draw",
}
MAX_LINES = 120


def _function_lengths() -> dict[tuple[str, str], int]:
    out = {}
    for p in ROOT.rglob("*.py"):
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                key = (p.relative_to(ROOT).as_posix(), node.name)
                out[key] = max(out.get(key, 0), node.end_lineno - node.lineno + 1)
    return out


def test_no_function_is_longer_than_the_limit_unless_listed():
    lengths = _function_lengths()
    long = {k: n for k, n in lengths.items() if n > MAX_LINES and k not in LONG_FUNCTIONS}
    assert not long, (
        f"functions over {MAX_LINES} lines (split them or list them with a reason): {long}"
    )
    gone = [k for k in LONG_FUNCTIONS if lengths.get(k, 0) <= MAX_LINES]
    assert not gone, (
        f"listed as long but now within {MAX_LINES} lines (drop them from the list): {gone}"
    )


def test_model_compilation_is_staged():
    """``Model.from_spec`` is a few lines over the named stages of ``femld.compile``, each
    short."""
    lengths = _function_lengths()
    assert lengths[("model.py", "from_spec")] <= 15
    from femld.compile import STAGES

    for stage in STAGES:
        assert lengths[("compile.py", stage.__name__)] <= 60, stage.__name__


def test_one_conversion_of_a_network_into_a_spec_or_model():
    """``femld.model.as_spec`` / ``as_model`` are the one way a function taking "a network"
    (a ModelSpec, Scene or Model) gets its spec or compiled model; nothing under
    ``femld/networks`` tells a Scene from a spec by itself."""
    import femld
    from femld.model import as_model, as_spec

    sc = femld.Scene.model_validate(
        {"model": {"filaments": [{"id": "f", "points": [[0, 0], [1, 0]], "n_elements": 2,
                                  "material": {"EI": 1.0}}],
                   "supports": [{"type": "clamp", "filament": "f", "at": "start"}]}}
    )  # fmt: skip
    m = sc.compile()
    assert as_spec(sc) is sc.model and as_spec(m) is m.spec and as_spec(sc.model) is sc.model
    assert as_model(m) is m and as_model(sc).n_red == m.n_red
    with pytest.raises(TypeError, match="ModelSpec, Scene or Model"):
        as_spec({"model": {}})
    for p in (ROOT / "networks").glob("*.py"):
        assert "isinstance(obj, Scene)" not in p.read_text(), p.name
        assert "isinstance(network, Scene)" not in p.read_text(), p.name
