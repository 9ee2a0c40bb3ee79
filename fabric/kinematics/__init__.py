"""Pure-array kernels of the Kuhn & Bagi (2005) contact-motion decomposition.

Arrays in, arrays out: the vector component is on the last axis (3 in 3D, 2 in the
plane, where spins are scalar z rates), any leading shape broadcasts, and nothing here
knows of xarray or dask. ``fabric.decompose`` maps these over labelled, chunked data.

Closed-form kernels (exact, vectorised; no per-contact inversion):

========================  ===========================  ==========
kernel                    motion                       paper
========================  ===========================  ==========
``rigid_motion``          rigid translation, rotation  eq. 24/26
``deformation``           translational deformation    eq. 29-30
``split_deformation``     indentation and sliding      eq. 45
``rolling_1``             Type 1 rolling               eq. 33
``twisting``              twisting (3D)                eq. 34
``rolling_2``             Type 2 rolling (3 scalars)   eq. 43
``rolling_3_spheres``     Type 3 rolling, spheres      eq. 44
``rolling_3``             Type 3 rolling, any shape    eq. 44
========================  ===========================  ==========

``configuration_increments`` gives Type 1 rolling, twisting, Type 3 rolling and sliding
over an interval from its two configurations (orientations and normals of spheres, or
angles of disks in 2D; for a flat wall also the contact point's travel over it), finite,
not integrated rates (:mod:`fabric.kinematics.increments`).

``move_reference`` gives the arm and velocity of a body measured at another reference
point (rigid-body kinematics: clumps measured at their centres of mass).

The matrix form ([T] and the [A(.)] blocks) is in :mod:`fabric.kinematics.matrices`.

:mod:`fabric.kinematics.shapes` gives the outward normal and the curvature tensor of
ellipsoids and superquadrics (as LIGGGHTS defines them) at a point, and an ellipsoid's
point with a given normal: the ``K^p``, ``K^q`` of ``rolling_3`` for non-spherical particles.
"""

from . import matrices, shapes
from .increments import configuration_increments
from .deformation import deformation, split_deformation
from .reference import move_reference
from .rigid import rigid_motion
from .rolling_2 import rolling_2
from .rolling_3 import rolling_3, rolling_3_spheres, tangent_pinv
from .rotation import rolling_1, twisting

__all__ = [
    "matrices",
    "shapes",
    "rigid_motion",
    "deformation",
    "split_deformation",
    "rolling_1",
    "twisting",
    "rolling_2",
    "rolling_3",
    "rolling_3_spheres",
    "tangent_pinv",
    "move_reference",
    "configuration_increments",
]
