"""One PMLSM axis: position control over the drive's current loop.

Pure numpy modules (no rclpy): :mod:`.smc` (integral sliding-mode controller, Eqs. 7-10),
:mod:`.pid` (the PID baseline), :mod:`.estimation` (velocity from the encoder),
:mod:`.axis` (the whole axis: velocity, position law, q-axis current command).
"""

import pmlsm_msgs_py  # noqa: F401,E402  (first: one BLAS thread before numpy loads, see there)
