"""Powertrain and chassis components as pure, compiled step functions.

Each module holds one component's physics: its parameters are a section of
:class:`sim_core.params.VehicleParams` (compiled into the kernel's parameter row ``q``), its
state is a few columns of the kernel's state row, and its step is a pure function of numbers
that can be called and tested alone (numba-compiled functions are callable from Python).
:func:`sim_core.kernel.advance` composes them into the vehicle.
"""

# Every compiled function of the model is cached stamped with all the sources its code depends
# on (sim_core.numba_cache); this package runs before any component module defines one.
from sim_core import numba_cache as numba_cache
