"""Coordination of N PMLSM axes in a ring, and the metrics that judge it.

Pure numpy modules (no rclpy): :mod:`.reference` (square wave, step, point-to-point),
:mod:`.coupling` (tracking and synergistic errors, strategies parallel / master-slave /
fixed-gain ACC / variable-gain ACC), :mod:`.fuzzy` (the Mamdani gain schedule of section
3.2), :mod:`.metrics` (steady-state and transient figures of Tables 2 and 3).
"""

import pmlsm_msgs_py  # noqa: F401,E402  (first: one BLAS thread before numpy loads, see there)
