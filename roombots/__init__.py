"""Roombots metamodule model and its algorithms (pure: numpy, no I/O)."""
