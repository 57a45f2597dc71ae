"""Constants for compiled calls that numba must not specialize on.

numba types a Python constant passed as an argument (``False``, ``0``, a column offset) as a
*literal* and compiles the callee once more for each literal value it meets: the wrench
passes were compiled five times, the curve evaluation once per curve, the axis function once
per axis. A numpy scalar is typed as a plain ``bool`` or ``int64`` and shares one compiled
version with the non-constant calls. Pass these instead of the bare constants.
"""

import numpy as np

FALSE = np.bool_(False)
TRUE = np.bool_(True)
ZERO = np.int64(0)
AXES = tuple(np.int64(k) for k in range(6))
