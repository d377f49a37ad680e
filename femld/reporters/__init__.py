"""Reporters: consumers of simulation snapshots (in-memory arrays, summary JSON, recordings)."""

from .base import MemoryReporter, Reporter, Snapshot

__all__ = ["Reporter", "Snapshot", "MemoryReporter", "RerunReporter", "VtuReporter"]


def __getattr__(name):  # optional dependencies load only when used
    if name == "RerunReporter":
        from .rerun import RerunReporter

        return RerunReporter
    if name == "VtuReporter":
        from .vtu import VtuReporter

        return VtuReporter
    raise AttributeError(name)
