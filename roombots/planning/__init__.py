"""Milestones, the neighbour relation, the roadmap, the planners and path verification.
May import :mod:`roombots.model` and :mod:`roombots.clouds`."""
