"""granular-fabric: kinematics and fabric of granular materials.

Contact snapshots of DEM simulations as labelled xarray datasets over time x contact;
the relative motion of every contact decomposed into rigid motion, translational
deformation (indentation, sliding) and rotational deformation (three types of
rolling, and twisting) exactly as Kuhn & Bagi (2005) define them; lazily over dask.
"""

# Eager: what costs little (numpy, xarray and fabric's own light modules), the accessor
# (``ds.fabric`` is registered by ``import fabric``), and the functions named like their
# own modules (``fabric.lazy``). The rest is imported on first use: ``fabric.analyses``
# and ``fabric.io`` (dask.array, netCDF4, scipy), numba by the first ``decompose``.
from . import data, errors, kinematics, schema
from .accessor import FabricAccessor
from .checks import validate
from .errors import (ArchiveBusy, ArchiveError, BandError, CellRateWarning, ContractError, DumpError, DumpWarning, ExportError,  # noqa: F401
                     FabricError, FabricWarning, FrameError, LogError, MercuryError, MergeableWarning,  # noqa: F401
                     MissingVariable,  # noqa: F401
                     UnknownParticles, YadeError)  # noqa: F401  (exported: __all__ takes the classes of errors.__all__)
from .decompose import ALL_MOTIONS, decompose
from .engine_motions import engine_motions
from .lazy import attach, submodules_of

__getattr__, __dir__ = attach(__name__, {"open_archive": "io"}, submodules=submodules_of(__path__))
del attach, submodules_of

__version__ = "0.1.0.dev0"

__all__ = [
    "decompose",
    "engine_motions",
    "open_archive",
    "io",
    "analyses",
    "validate",
    "errors",
    "data",
    "ALL_MOTIONS",
    "kinematics",
    "schema",
    "FabricAccessor",
]
__all__ += [name for name in errors.__all__ if name[0].isupper()]  # the exception and warning classes
