"""Cautions that come from the project's own measurements.

``benchmarks/stride.py`` (results: ``benchmarks/results/stride_accuracy.md``) subsampled an
every-step YADE simple-shear history (``tests/data/yade/dense``) and compared what the
library computes from the sparser snapshots with stride 1. Increments between snapshots
(``increments="rates"``: the trapezoid integral of the rates over each interval) hold up to a
stride of 4 steps and break down beyond: the contacts' rolling and sliding rates
decorrelate within about 8 steps (lag correlation of the rate vectors 0.55-0.66 at 8
steps), so the trapezoid no longer integrates them. :func:`check_increment_stride` warns
with those figures when a history's snapshots are further apart. Configuration increments
(``fabric.analyses.increments``, from the orientations) do not integrate rates and are not checked.
"""

from __future__ import annotations

import warnings

import numpy as np
import xarray as xr

from .checks import FabricWarning
from ._deprecation import outside_stacklevel, renamed_arguments

__all__ = ["STRIDE_STUDY", "SUPPORTED_STRIDE", "SparseIncrementsWarning", "check_increment_stride"]

#: Snapshot spacing [steps] up to which the stride study supports increments.
SUPPORTED_STRIDE = 4

#: Stride [steps] -> (share of contacts whose class changes, error of the rolling
#: fraction) for increments against stride 1, and the error of the rolling fraction from
#: the instantaneous rates averaged over the same window (stride_accuracy.md, dense history).
STRIDE_STUDY = {4: (0.0055, 0.0026, 0.003), 8: (0.039, 0.010, 0.0052), 16: (0.21, 0.088, 0.0092)}


class SparseIncrementsWarning(FabricWarning):
    """Increments over snapshots further apart than the stride study supports.

    Filter it like any warning, e.g.
    ``warnings.filterwarnings("ignore", category=SparseIncrementsWarning)``.
    """


@renamed_arguments(out="ds")
def check_increment_stride(ds: xr.Dataset, stacklevel: int | None = None) -> None:
    """Warn (:class:`SparseIncrementsWarning`) if ``ds``'s snapshots are more than
    :data:`SUPPORTED_STRIDE` steps apart.

    Parameters
    ----------
    ds : xarray.Dataset
        A contact history with a ``step`` coordinate or variable along ``time``. Without
        one, or with a lazy (dask) one, nothing is checked: the check reads no data
        (``fabric summarize`` loads the steps first).
    stacklevel : int, optional
        Passed to :func:`warnings.warn`; default: the first caller outside the package.
    """
    if "step" not in ds.variables or ds["step"].dims != ("time",) or ds.sizes["time"] < 2:
        return
    if ds["step"].chunks is not None:
        return
    gaps = np.diff(np.asarray(ds["step"].values, dtype=np.int64))
    if gaps.size == 0 or gaps.max() <= SUPPORTED_STRIDE:
        return
    study = "; ".join(f"{s} steps: {100 * c:.2g}% of the classes changed, rolling fraction off by {100 * f:.2g}%"
                      for s, (c, f, _) in STRIDE_STUDY.items())
    warnings.warn(
        f"increments over snapshots {int(np.median(gaps))} steps apart (median; largest {int(gaps.max())}): the "
        f"project's stride study (benchmarks/results/stride_accuracy.md, every-step YADE simple shear) supports "
        f"them up to {SUPPORTED_STRIDE} steps. Against every-step snapshots, increments over {study}; on the "
        "embedded sample (508 steps apart) doubling the spacing changed 12% of the classes. Classify the "
        "instantaneous rates instead (increments=False; fabric summarize without --increments: averaged over 16 "
        f"steps they kept the rolling fraction within {100 * STRIDE_STUDY[16][2]:.2g}%), or record snapshots at "
        f"most {SUPPORTED_STRIDE} steps apart. Configuration increments integrate no sampled rate (in the same "
        "study no persisting contact changed class with them at 16 or 64 steps): increments=True takes them where "
        "the history has the particles' orientations (YADE recorder version 3; "
        "fabric.analyses.configuration_increments), increments='configuration' asks for them.",
        SparseIncrementsWarning, stacklevel=outside_stacklevel() if stacklevel is None else stacklevel,
    )
