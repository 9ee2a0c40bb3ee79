"""The exceptions and warnings of granular-fabric, in one hierarchy.

Every error the package raises on purpose is a :class:`FabricError`, so that one
``except fabric.FabricError`` catches them all. Each also keeps the built-in base it has
always had (``ValueError`` for bad input, ``KeyError`` for a missing variable,
``TimeoutError`` for a busy archive), so code written against those still works::

    FabricError
    ├── ContractError (ValueError)        a dataset does not follow the data contract
    │   ├── MissingVariable (KeyError)    a variable a computation needs is absent
    │   └── UnknownParticles (KeyError)   contacts name particle ids the particle data lack
    ├── DumpError (ValueError)            a LAMMPS/LIGGGHTS dump file
    │   └── LogError                      a LAMMPS/LIGGGHTS log file
    ├── YadeError (ValueError)            a YADE recorder snapshot
    ├── MercuryError (ValueError)         a MercuryDPM file
    ├── FrameError (ValueError)           a frame handed to from_frames
    ├── ArchiveError (ValueError)         a fabric archive
    ├── ArchiveBusy (TimeoutError)        an archive's lock held by another writer
    ├── ExportError (ValueError)          bad input to the VTK export
    └── BandError (ValueError)            a profile without exactly one shear band

    FabricWarning (UserWarning)           suspicious but computable data
    └── DumpWarning                       a dump read with losses

The classes are defined here and re-exported where they were defined before
(``fabric.checks.ContractError``, ``fabric.io.dump.DumpError``, ...).
"""

from __future__ import annotations

from collections.abc import Container, Hashable, Iterable

__all__ = [
    "FabricError",
    "ContractError",
    "MissingVariable",
    "UnknownParticles",
    "DumpError",
    "LogError",
    "YadeError",
    "MercuryError",
    "FrameError",
    "ArchiveError",
    "ArchiveBusy",
    "ExportError",
    "BandError",
    "FabricWarning",
    "DumpWarning",
    "require_variables",
]


class FabricError(Exception):
    """Base of every error granular-fabric raises on purpose."""


class ContractError(FabricError, ValueError):
    """A dataset does not follow the data contract; the message lists every problem."""


class MissingVariable(ContractError, KeyError):
    """A variable that a computation needs is not in the dataset.

    A :class:`ContractError` (as the contract's own checks raise) and a ``KeyError`` (as
    ``ds[name]`` raises), so either ``except`` catches it. ``names`` holds the missing
    variables.
    """

    def __init__(self, message: str, names: Iterable[str] = ()):
        super().__init__(message)
        self.names = tuple(names)

    def __str__(self) -> str:  # KeyError's own __str__ shows the message quoted, as a key
        return str(self.args[0]) if self.args else ""

    def __reduce__(self):  # through pickle (a dask worker, a convert worker) with its names
        return type(self), (str(self), self.names)


class UnknownParticles(ContractError, KeyError):
    """Contacts name particle ids that are not in the dataset's ``particle`` coordinate.

    A :class:`ContractError` and a ``KeyError`` (as a failed lookup raises). ``ids``
    holds the unknown ids (all of them; the message shows the first 20).
    """

    def __init__(self, message: str, ids: Iterable[object] = ()):
        super().__init__(message)
        self.ids = tuple(ids)

    def __str__(self) -> str:  # (KeyError's own __str__ quotes the message as a key)
        return str(self.args[0]) if self.args else ""

    def __reduce__(self):
        return type(self), (str(self), self.ids)


class DumpError(FabricError, ValueError):
    """A dump file is unreadable, truncated (with ``strict=True``) or inconsistent."""


class LogError(DumpError):
    """A log that does not give the box rate (unsupported command or style, inconsistency)."""


class YadeError(FabricError, ValueError):
    """A file that is not a complete, finite YADE recorder snapshot (:mod:`fabric.io.yade`)."""


class MercuryError(FabricError, ValueError):
    """A MercuryDPM file that does not follow the layout of :mod:`fabric.io.mercury`."""


class FrameError(FabricError, ValueError):
    """A frame handed to ``from_frames`` is missing columns or holds inconsistent rows."""


class ArchiveError(FabricError, ValueError):
    """A file is not a fabric archive, or data do not fit the archive they go into."""


class ArchiveBusy(FabricError, TimeoutError):
    """Another writer holds an archive's lock for longer than the wait allowed."""


class ExportError(FabricError, ValueError):
    """Bad input to :func:`fabric.io.to_vtk`; ``option`` names the argument at fault."""

    def __init__(self, option: str, message: str):
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message

    def __reduce__(self):
        return type(self), (self.option, self.message)


class BandError(FabricError, ValueError):
    """A profile given to :func:`fabric.analyses.shear_band` has no band, or two."""


class FabricWarning(UserWarning):
    """Something in the data is suspicious but computable (e.g. NaN in active contacts)."""


class DumpWarning(FabricWarning):
    """A dump was read with losses (e.g. an incomplete last snapshot was dropped)."""


#: What :func:`require_variables` suggests by default: the missing variables are motions.
DECOMPOSE_HINT = "compute them with fabric.decompose(ds, motions=[...]) or add them to the dataset"


def require_variables(ds: Container[Hashable], names: Iterable[str], why: str, hint: str = DECOMPOSE_HINT) -> None:
    """Raise :class:`MissingVariable` naming those of ``names`` not in ``ds``.

    Parameters
    ----------
    ds : xarray.Dataset or any container of names
        What to look in (``name in ds``).
    names : iterable of str
        The variables needed.
    why : str
        What needs them, for the message (``"fabric_tensor(kind='normal')"``).
    hint : str
        What to do about it, after the names.
    """
    missing = [n for n in names if n not in ds]
    if missing:
        raise MissingVariable(f"{why} needs the variables {missing}; {hint}", missing)
