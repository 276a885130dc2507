"""Readers for glacier_sph output, shared by every script under scripts/."""
from .reader import Snapshot, parse_config_text, read_diagnostics, read_snapshot, snapshot_files

__all__ = ["Snapshot", "parse_config_text", "read_diagnostics", "read_snapshot", "snapshot_files"]
