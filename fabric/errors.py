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
    ├── DumpWarning                       a dump read with losses
    └── MergeableWarning                  carries its numbers: one per read, however cut
        └── CellRateWarning               a cell rate differenced from a box whose rate changed

The classes are defined here and re-exported where they were defined before
(``fabric.checks.ContractError``, ``fabric.io.dump.DumpError``, ...).
"""

from __future__ import annotations

from collections.abc import Container, Hashable, Iterable, Sequence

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
    "MergeableWarning",
    "CellRateWarning",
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


class MergeableWarning(FabricWarning):
    """A warning that carries its numbers, so that the same warning from many pieces of one
    read (the blocks and ranges of ``fabric convert``) is shown once, merged.

    A subclass keeps its fields as attributes, builds its message from them, pickles
    through them (``__reduce__``: it crosses a process pool and dask workers) and says
    how several of its warnings become one (:meth:`merge`). Warnings merge when they have
    the same class, the same origin (file and line) and the same :meth:`key`.
    """

    def key(self) -> tuple:
        """What must agree between two warnings of this class for them to merge (default: nothing)."""
        return ()

    @classmethod
    def merge(cls, warnings: Sequence[MergeableWarning]) -> MergeableWarning:
        """One warning standing for ``warnings`` (in the order they were raised; deterministic)."""
        raise NotImplementedError


class CellRateWarning(MergeableWarning):
    """The cell rate was estimated by central differences of the box history, but the box's
    rate was not constant between snapshots (:func:`fabric.io.frames.three_point_rate`).

    Parameters
    ----------
    source : str
        The files read.
    component : tuple of int
        ``(r, c)``: the entry ``cell[r, c]`` whose one-sided differences changed most.
    jump : float
        By how much they changed [m/s]: the bound; the central difference's error there is
        at least half of it.
    time : float
        The snapshot where they did [s].
    scale : float
        The largest one-sided rate of the cell in what was read [m/s].
    count : int
        How many warnings (blocks, ranges) this one stands for.
    """

    def __init__(self, source: str, component: tuple[int, int], jump: float, time: float, scale: float,
                 count: int = 1):
        self.source, self.component, self.jump, self.time = source, tuple(int(k) for k in component), float(jump), float(time)
        self.scale, self.count = float(scale), int(count)
        r, c = self.component
        merged = f"; the worst of {self.count} blocks read that warned" if self.count > 1 else ""
        super().__init__(
            f"{source}: cell_rate estimated from differences of the box history, but the rate was not constant "
            f"between snapshots (a servo-controlled box, or a box written with few digits): the one-sided "
            f"differences of cell[{r},{c}] change by up to {self.jump:.3g} m/s at time {self.time!r} s "
            f"({self.jump / self.scale:.2%} of the largest rate {self.scale:.3g} m/s{merged}). The image velocity of a "
            f"contact across the boundary may then be off by {self.jump / 2:.3g} m/s or more per cell crossed. "
            "Give the engine's rate: the log (log=), cell_rate= or erate=.")

    def __reduce__(self):
        return type(self), (self.source, self.component, self.jump, self.time, self.scale, self.count)

    @classmethod
    def merge(cls, warnings: Sequence[CellRateWarning]) -> CellRateWarning:
        """The worst bound (the first of equal ones) with its place, time and files; the largest
        rate of all; the count of all. One warning is returned as it is."""
        if len(warnings) == 1:
            return warnings[0]
        worst = max(warnings, key=lambda w: w.jump)  # max keeps the first of equal ones
        return cls(worst.source, worst.component, worst.jump, worst.time, max(w.scale for w in warnings),
                   sum(w.count for w in warnings))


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
