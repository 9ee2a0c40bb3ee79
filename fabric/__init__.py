"""granular-fabric: kinematics and fabric of granular materials.

Contact snapshots of DEM simulations as labelled xarray datasets over time x contact;
the relative motion of every contact decomposed into rigid motion, translational
deformation (indentation, sliding) and rotational deformation (three types of
rolling, and twisting) exactly as Kuhn & Bagi (2005) define them; lazily over dask.
"""

from . import analyses, data, errors, io, kinematics, schema
from .accessor import FabricAccessor
from .checks import validate
from .errors import (ArchiveBusy, ArchiveError, BandError, ContractError, DumpError, DumpWarning, ExportError,  # noqa: F401
                     FabricError, FabricWarning, FrameError, LogError, MercuryError, MissingVariable,  # noqa: F401
                     UnknownParticles, YadeError)  # noqa: F401  (exported: __all__ takes the classes of errors.__all__)
from .decompose import ALL_MOTIONS, decompose
from .engine_motions import engine_motions
from .io import open_archive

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
