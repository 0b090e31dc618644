"""Nondimensional state units: positions and velocities in 100 px (per s), angles in rad.

Pixel and radian coordinates differ by two orders of magnitude; regressions and the
IOC recovery matrix are badly conditioned in raw units (guide, Sec. 2).
"""

from __future__ import annotations

import numpy as np

#: ``z = STATE_SCALE * x``: diagonal of the map from raw state to nondimensional state.
STATE_SCALE = np.array([1e-2, 1e-2, 1e-2, 1e-2, 1.0, 1.0])
