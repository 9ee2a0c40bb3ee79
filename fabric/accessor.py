"""The ``ds.fabric`` accessor: each method delegates to the public function of the same name."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import xarray as xr

from . import checks
from ._deprecation import renamed_arguments
from .decompose import decompose as _decompose


@xr.register_dataset_accessor("fabric")
class FabricAccessor:
    """Granular-fabric methods on a contact dataset (``ds.fabric.decompose()``, ...)."""

    def __init__(self, ds: xr.Dataset):
        self._ds = ds  # cheap: xarray caches one accessor per object

    @renamed_arguments(engine="backend")
    def decompose(self, motions: Iterable[str] | str | None = None, **kwargs: Any) -> xr.Dataset:
        """Kuhn & Bagi (2005) contact motions; see :func:`fabric.decompose` (eq. 24-46)."""
        return _decompose(self._ds, motions, **kwargs)

    def engine_motions(self, engines: Iterable[str] = ("lammps", "mercurydpm", "liggghts", "yade"),
                       **kwargs: Any) -> xr.Dataset:
        """The engines' own rolling definitions beside Kuhn & Bagi's; see :func:`fabric.engine_motions`."""
        from .engine_motions import engine_motions

        return engine_motions(self._ds, engines, **kwargs)

    def validate(self, variables: Iterable[str] | None = None, **kwargs: Any) -> None:
        """Check against the data contract; see :func:`fabric.validate`."""
        return checks.validate(self._ds, variables, **kwargs)

    @property
    def planar(self) -> bool:
        """True for a 2D scene (``i`` = x, y)."""
        return checks.is_planar(self._ds)
