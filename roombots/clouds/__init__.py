"""Collision clouds: the public cloud API (:mod:`.api`), the sweep kernel split by job, the
end-effector trajectory length (EETL), cloud algebra, and the report's baselines and
optimisers. May import :mod:`roombots.model`."""
