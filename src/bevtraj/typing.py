"""The package's NumPy array type aliases, in one place (as ``av2.utils.typing`` in av2-api)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

NDArray = npt.NDArray[Any]
"""An array of any dtype."""
NDArrayF = npt.NDArray[np.floating[Any]]
"""A floating-point array."""
NDArrayB = npt.NDArray[np.bool_]
"""A boolean array (a mask)."""
NDArrayI = npt.NDArray[np.intp]
"""An index array."""
