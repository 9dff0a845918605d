"""The control layer's array types, defined once for the whole project."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

FloatArray: TypeAlias = NDArray[np.float64]
"""An array of float64: an (N, 2) block of positions in m, a vector of angles in rad, ..."""
