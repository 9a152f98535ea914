"""Control: the interface every controller implements, and the drives' current loops.

* :mod:`~mobman_pin.control.interface`: :class:`Controller`, :class:`Measurement`,
  :class:`Reference`, :class:`NominalModel` (what a controller sees and returns);
* :mod:`~mobman_pin.control.current_loops`: :class:`CurrentLoop` and the three shipped loops
  (:class:`VoltageOutput`, :class:`PICurrentLoop`, :class:`RobustCurrentLoop`, the paper's
  (5.11)-(5.12)).
"""

from mobman_pin.control.current_loops import (
    CurrentLoop,
    PICurrentLoop,
    RobustCurrentLoop,
    VoltageOutput,
    solve_robust_error,
)
from mobman_pin.control.interface import (
    Controller,
    Measurement,
    NominalModel,
    Reference,
    check_command,
)

__all__ = ["Controller", "CurrentLoop", "Measurement", "NominalModel", "PICurrentLoop", "Reference",
           "RobustCurrentLoop", "VoltageOutput", "check_command", "solve_robust_error"]
