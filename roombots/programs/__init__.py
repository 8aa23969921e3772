"""The instruction language, the program runner, docking approaches, plates and the plate
hand-over. May import :mod:`roombots.model`, :mod:`roombots.clouds` and
:mod:`roombots.planning`."""
