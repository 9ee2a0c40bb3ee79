"""The specialised kernels of commit 028d990, kept for comparison: one closure per motion set.

Until issue 13, ``fabric.kinematics.fused`` compiled one kernel per set of motions,
the flags of the motions not asked for being closure constants (their branches removed
at compile time). numba cannot keep those closures in its disk cache, so every process
compiled them again. ``benchmarks/first_call.py`` compares the module-level kernels (the motion set a runtime argument) with these, for
speed and bit for bit. They are built from that commit's ``fabric/kinematics/fused.py``
itself (self-contained: numpy, numba), read from git, not kept as a copy.
"""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import numpy as np

from fabric.kinematics.fused import output_buffers

REVISION = "028d990"
_PATH = "fabric/kinematics/fused.py"


def _module_at(revision: str, path: str) -> types.ModuleType:
    """The module ``path`` as it was at ``revision`` of this repository (``git show``)."""
    root = Path(__file__).resolve().parents[1]
    shown = subprocess.run(["git", "-C", str(root), "show", f"{revision}:{path}"], capture_output=True, text=True)
    if shown.returncode:
        raise RuntimeError(f"benchmarks/_specialised.py builds the old kernels from {path} at commit {revision}, "
                           f"read with git: this needs a git checkout with that commit ({shown.stderr.strip()})")
    source = shown.stdout
    name = f"fused_at_{revision}"
    module = types.ModuleType(name)
    module.__file__ = f"{revision}:{path}"
    sys.modules[name] = module  # numba and functools look functions' modules up
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module


_OLD = _module_at(REVISION, _PATH)
OUTPUTS = _OLD.OUTPUTS  # their order: the flags' and the buffers' (the same today)


def kernel(d: int, flags: tuple, normalize: bool, parallel: bool):
    """The compiled kernel for a dimension, a tuple of output flags (order of
    :data:`OUTPUTS`), normalization and threading; compiled once per process."""
    return _OLD.kernel(d, flags, normalize, parallel)


def decompose_spheres(inputs: dict, motions, *, normalize=False, parallel=True, dtype=np.float64):
    """The old :func:`fabric.kinematics.fused.decompose_spheres` for inputs that are all
    given, contiguous ``(N, d)`` / ``(N,)`` arrays of ``dtype``; no value checks."""
    d = inputs["normal"].shape[-1]
    names = ("normal", "arm_p", "arm_q", "velocity_p", "spin_p", "velocity_q", "spin_q", "radius_p", "radius_q")
    size = inputs["normal"].shape[0]
    wanted = set(motions)
    flags, outs = output_buffers(motions, size, d, dtype)
    mask = np.broadcast_to(np.zeros(1, bool), (size,))
    kernel(d, flags, bool(normalize), bool(parallel))(*(inputs[k] for k in names), mask, np.inf, *outs)
    return {name: out for name, out in zip(OUTPUTS, outs) if name in wanted}
