"""The array type of the kernels: ``FloatArray``, a numpy array of floats (any precision).

The kernels take and return plain numpy arrays, float32 or float64, with the component on the
last axis (``(..., 3)`` in 3D, ``(..., 2)`` in the plane, ``(...)`` for a scalar or a 2D spin);
the shapes are in each function's docstring, which a type cannot say.

``FloatArray``: ``numpy.typing.NDArray[numpy.floating]``, the annotation of every kernel's
array arguments and results (``from fabric.kinematics.arrays import FloatArray``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Nothing for the API reference to render: autodoc cannot format a generic alias (``FloatArray``
#: is described above, in the module's docstring).
__all__: list[str] = []

#: A numpy array of floats (``numpy.typing.NDArray[numpy.floating]``), float32 or float64.
FloatArray = NDArray[np.floating[Any]]
