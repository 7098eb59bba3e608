"""Simulated drives and permanent magnet linear synchronous motors (PMLSMs).

Pure numpy modules (no rclpy): :mod:`.motors` (parameters), :mod:`.plant` (dq model,
20 kHz PI current loop, mechanics), :mod:`.loads`, :mod:`.encoder`. The :mod:`.bench`
subpackage wires every pure piece of the bench into the in-process engine and the
``pmlsm`` command.
"""

import pmlsm_msgs_py  # noqa: F401,E402  (first: one BLAS thread before numpy loads, see there)
