"""Name registries for plugins: element types, integrators and observables.

A registry maps a scene name (``beam2d``, ``euler-maruyama``, ``midpoint_w2``) to a class or
function.  Built-ins register themselves when their module is imported; third-party packages add
entries through the entry-point groups ``femld.elements``, ``femld.integrators`` and
``femld.observables`` without editing femld.  This module imports nothing else from femld, so
every layer may use it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib import metadata
from typing import Any

__all__ = ["Registry", "UnknownNameError", "elements", "integrators", "observables"]


class UnknownNameError(KeyError, ValueError):
    """A scene named a plugin that no registry entry provides."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class Registry:
    """A name -> object map that loads its built-ins and entry points on first use.

    Parameters
    ----------
    kind : str
        What the entries are, used in messages ("element type").
    group : str
        Entry-point group searched for third-party entries.
    builtins : tuple of str
        Modules whose import registers the built-in entries.
    """

    def __init__(self, kind: str, group: str, builtins: tuple[str, ...]):
        self.kind = kind
        self.group = group
        self._builtins = builtins
        self._entries: dict[str, Any] = {}
        #: entry points that failed to load: name -> "module:attr: ErrorType: message"
        self.failed: dict[str, str] = {}
        self._loaded = False

    def register(self, name: str) -> Callable[[Any], Any]:
        """Class/function decorator that registers ``obj`` under ``name``."""

        def deco(obj: Any) -> Any:
            self._entries[name] = obj
            return obj

        return deco

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for mod in self._builtins:
            importlib.import_module(mod)
        try:
            eps = metadata.entry_points(group=self.group)
        except Exception:  # pragma: no cover - broken metadata must not break femld
            eps = []
        for ep in eps:
            if ep.name not in self._entries:
                try:
                    self._entries[ep.name] = ep.load()
                except Exception as e:  # a broken plugin must not break femld: kept, reported
                    self.failed[ep.name] = f"{ep.value}: {type(e).__name__}: {e}"

    def names(self) -> list[str]:
        """Sorted list of registered names."""
        self._load()
        return sorted(self._entries)

    def get(self, name: str) -> Any:
        """Return the entry for ``name`` or raise :class:`UnknownNameError` listing known names."""
        self._load()
        try:
            return self._entries[name]
        except KeyError:
            known = ", ".join(self.names())
            if name in self.failed:
                raise UnknownNameError(
                    f"{self.kind} {name!r} is installed as a plugin (entry point group "
                    f"{self.group!r}) but failed to load: {self.failed[name]}; fix or "
                    f"reinstall the package that provides it (known {self.kind}s: {known})"
                ) from None
            broken = (
                f" (plugins that failed to load: {', '.join(sorted(self.failed))})"
                if self.failed
                else ""
            )
            raise UnknownNameError(
                f"unknown {self.kind} {name!r}; known {self.kind}s: {known}{broken}"
            ) from None

    def __contains__(self, name: str) -> bool:
        self._load()
        return name in self._entries


elements = Registry(
    "element type",
    "femld.elements",
    (
        "femld.elements.beam2d",
        "femld.elements.beam3d",
        "femld.elements.beam2d_twistbend",
        "femld.elements.beam3d_twistbend",
    ),
)
integrators = Registry(
    "integrator",
    "femld.integrators",
    (
        "femld.integrators.euler_maruyama",
        "femld.integrators.finite_axial_drag",
        "femld.integrators.implicit",
        "femld.integrators.metropolis",
    ),
)
observables = Registry("observable", "femld.observables", ("femld.observables",))
