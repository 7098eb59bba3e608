"""Simulated drives and permanent magnet linear synchronous motors (PMLSMs).

Pure numpy modules (no rclpy): :mod:`.motors` (parameters), :mod:`.plant` (dq model,
20 kHz PI current loop, mechanics), :mod:`.loads`, :mod:`.encoder`, the drives
(:mod:`.drives`) and the cabinet that configures them (:mod:`.cabinet`); the sim node
(:mod:`.sim_node`) and the composed process (:mod:`.composed`). The :mod:`.bench` library
wires every pure piece into the in-process engine; :mod:`.commands` are the ``pmlsm``
commands over it, :mod:`.faults` the fault suite, :mod:`.view` the live viewer.
"""

import pmlsm_msgs_py  # noqa: F401,E402  (first: one BLAS thread before numpy loads, see there)
