"""Online identification of each mover: recursive least squares and the exact ZOH map.

Pure numpy modules (no rclpy): :mod:`.rls` (Eq. 14 with forgetting factor, vectorised over
axes), :mod:`.zoh` (exact map between the ARX coefficients (a1, a2, b0, b1) and the mover's
mass M, viscous friction B and any stiffness K), :mod:`.identifier` (the online identifier of
N axes: well-conditioned regression, excitation guard, termination by Eq. 16), and
:mod:`.kernels` (their numba kernels, in one file, which the engine's compiled loop calls too).
"""

import pmlsm_msgs_py  # noqa: F401,E402  (first: one BLAS thread before numpy loads, see there)
