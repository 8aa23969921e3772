"""The metamodule model: constants and conventions, kinematics, shapes, solids, IK, URDF text.

The constants of ``shared/ROOMBOTS_MODEL.md`` live in :mod:`roombots.model.constants` (one
module owns them) and are re-exported here, so ``from roombots import model; model.BOX`` reads
them; the algorithms are the submodules (``roombots.model.kinematics``, ...). This package
imports nothing from the rest of :mod:`roombots`.
"""

from roombots.model.constants import *  # noqa: F403
from roombots.model.constants import __all__ as __all__
