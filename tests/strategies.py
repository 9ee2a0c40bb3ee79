"""Hypothesis strategies: random contact geometries and motions (3D and 2D)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

unit = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)


def vectors(d: int, scale: float = 1.0):
    return hnp.arrays(np.float64, (d,), elements=unit).map(lambda a: scale * a)


@st.composite
def normals(draw, d: int = 3):
    v = draw(hnp.arrays(np.float64, (d,), elements=unit).filter(lambda a: np.linalg.norm(a) > 0.1))
    return v / np.linalg.norm(v)


# Radii log-uniform over two decades: ratios up to 100.
radii = st.floats(-2.0, 0.0).map(lambda e: 10.0**e)


@st.composite
def pairs(draw, d: int = 3, centred: bool = False):
    """A contact: normal, radii, arms (reference points anywhere unless ``centred``) and motions."""
    normal = draw(normals(d))
    radius_p, radius_q = draw(radii), draw(radii)
    arm_p, arm_q = radius_p * normal, -radius_q * normal
    if not centred:
        arm_p = arm_p + draw(vectors(d, 0.5 * radius_p))
        arm_q = arm_q + draw(vectors(d, 0.5 * radius_q))
    k = 3 if d == 3 else 1
    spin = (lambda: draw(vectors(3))) if k == 3 else (lambda: np.float64(draw(unit)))
    return dict(
        normal=normal,
        radius_p=np.float64(radius_p),
        radius_q=np.float64(radius_q),
        arm_p=arm_p,
        arm_q=arm_q,
        velocity_p=draw(vectors(d)),
        velocity_q=draw(vectors(d)),
        spin_p=spin(),
        spin_q=spin(),
    )
