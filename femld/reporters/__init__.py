"""Reporters: consumers of simulation snapshots (in-memory arrays, summary JSON, recordings)."""

from .base import MemoryReporter, Reporter, Snapshot

__all__ = ["Reporter", "Snapshot", "MemoryReporter"]
