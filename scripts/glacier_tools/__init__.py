"""Readers for glacier_sph output, shared by every script under scripts/."""
from .reader import Snapshot, read_diagnostics, read_snapshot, snapshot_files

__all__ = ["Snapshot", "read_diagnostics", "read_snapshot", "snapshot_files"]
