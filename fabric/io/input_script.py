"""The contact computes a LAMMPS or LIGGGHTS run states: ``dump local`` columns without guessing.

A ``dump local`` header names only compute columns (``c_pl[3]``, ``c_pgl[12]``); what they
hold is in the ``compute`` command that defined them, which is in the input script and,
echoed after variable substitution, in the log (``log.lammps``, ``log.liggghts``).
:func:`read_computes` collects those commands; :func:`lammps_columns` and
:func:`liggghts_keywords` turn a dump's header into the ``keywords=`` of
:func:`fabric.io.read_lammps` / :func:`fabric.io.read_liggghts`.

What counts as a column (LAMMPS ``compute_pair_local.cpp``, ``compute_property_local.cpp``;
LIGGGHTS-PUBLIC 3.8 ``compute_pair_gran_local.cpp``):

* ``compute ID group pair/local v1 v2 ... [cutoff type|radius]``: one column per value,
  ``c_ID[k]`` the k-th (``c_ID`` where there is one);
* ``compute ID group property/local a1 a2 ... [cutoff type|radius]``: the same;
* ``compute ID group pair/gran/local kw ...`` and ``wall/gran/local``: every argument is a
  keyword; LIGGGHTS writes their groups in a fixed order
  (:data:`fabric.io.liggghts.LIGGGHTS_GROUPS`), so the keywords, not the columns, are returned.

Lines are read as LAMMPS reads them: ``#`` starts a comment, a trailing ``&`` continues the
line. A line holding ``$`` is skipped: in a log, LAMMPS echoes it again with the variables
substituted; in an input script its values are not known here (``include`` files are not
followed either), and a compute defined only so is reported as unresolved.
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..errors import DumpError
from .dump_text import read_text

__all__ = ["Compute", "StatedComputes", "liggghts_keywords", "lammps_columns", "read_computes"]

#: Compute styles whose columns a ``dump local`` of contacts holds.
STYLES = ("pair/local", "property/local", "pair/gran/local", "wall/gran/local")
_OPTIONS = ("cutoff",)  # pair/local and property/local: options after the values
_COLUMN = re.compile(r"^c_([A-Za-z0-9_]+)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class Compute:
    """One ``compute ID group style ...`` command.

    ``values`` are the per-column values (pair/local, property/local: the options after
    ``cutoff`` left out) or the keywords (pair/gran/local, wall/gran/local), or the
    arguments after the style (any other style); ``where`` is ``file:line``.
    """

    compute_id: str
    style: str
    values: tuple[str, ...]
    where: str


@dataclass(frozen=True)
class StatedComputes:
    """The computes of a run's log and/or input script, per compute ID, in file order.

    ``unresolved`` maps an ID to the ``file:line`` of definitions skipped for a ``$``.
    """

    files: tuple[str, ...]
    computes: dict
    unresolved: dict

    def describe(self) -> str:
        """The files read, for messages."""
        return " and ".join(self.files)

    def definitions(self, compute_id: str) -> tuple[Compute, ...]:
        """The distinct definitions of ``compute_id`` (by style and values), first one first."""
        seen, out = set(), []
        for c in self.computes.get(compute_id, ()):
            if (c.style, c.values) not in seen:
                seen.add((c.style, c.values))
                out.append(c)
        return tuple(out)


def read_computes(*sources: str | os.PathLike | None) -> StatedComputes | None:
    """The contact computes stated in a log and/or an input script (plain or compressed).

    Parameters
    ----------
    *sources : path or None
        ``log.lammps`` / ``log.liggghts`` and input scripts; None entries are ignored.

    Returns
    -------
    StatedComputes or None
        None when no source is given.
    """
    files = tuple(os.fspath(s) for s in sources if s is not None)
    if not files:
        return None
    computes: dict[str, list[Compute]] = {}
    unresolved: dict[str, list[str]] = {}
    for f in files:
        st = os.stat(f)
        found, skipped = _computes_of(f, st.st_size, st.st_mtime_ns)
        for c in found:
            computes.setdefault(c.compute_id, []).append(c)
        for cid, where in skipped:
            unresolved.setdefault(cid, []).append(where)
    return StatedComputes(files=files, computes=computes, unresolved=unresolved)


@functools.lru_cache(maxsize=64)
def _computes_of(path: str, size: int, mtime_ns: int) -> tuple[tuple[Compute, ...], tuple[tuple[str, str], ...]]:
    """The contact computes of one file (parsed once per file version: block readers ask per block)."""
    data, _, _ = read_text(path)
    lines = bytes(data).decode("utf-8", "replace").splitlines()
    found, skipped, k = [], [], 0
    while k < len(lines):
        number, text = k + 1, lines[k].split("#", 1)[0].strip()
        k += 1
        while text.endswith("&") and k < len(lines):
            text = text[:-1] + " " + lines[k].split("#", 1)[0].strip()
            k += 1
        words = text.split()
        if len(words) < 4 or words[0] != "compute":
            continue
        if "$" in text:
            skipped.append((words[1], f"{path}:{number}"))
            continue
        values = words[4:]
        if words[3] in ("pair/local", "property/local"):
            cut = next((i for i, w in enumerate(values) if w in _OPTIONS), len(values))
            values = values[:cut]
        found.append(Compute(words[1], words[3], tuple(values), f"{path}:{number}"))
    return tuple(found), tuple(skipped)


def _header_computes(header: Sequence[str]) -> list[tuple[str, str, int | None]]:
    """``(column, compute ID, index or None)`` of the header's ``c_ID[k]`` / ``c_ID`` columns."""
    out = []
    for col in header:
        m = _COLUMN.match(col)
        if m:
            out.append((col, m.group(1), None if m.group(2) is None else int(m.group(2))))
    return out


def _one_definition(stated: StatedComputes, compute_id: str, styles: Sequence[str], file: str,
                    fits=None, other_styles: str = "error") -> Compute | None:
    """The definition of ``compute_id`` among ``styles`` (None: not stated, or of another style
    with ``other_styles="skip"``); ``fits`` picks among several."""
    defs = [c for c in stated.definitions(compute_id) if c.style in styles]
    if not defs:
        others = [c for c in stated.definitions(compute_id)]
        if others and other_styles == "error":
            raise DumpError(f"{file}: its columns come from compute {compute_id}, which "
                            f"{others[0].where} defines as {others[0].style}, not {' or '.join(styles)}")
        return None
    if len(defs) > 1 and fits is not None:
        defs = [c for c in defs if fits(c)] or defs
    if len(defs) > 1:
        listed = "; ".join(f"{c.where}: {' '.join(c.values)}" for c in defs)
        raise DumpError(f"{file}: compute {compute_id} is defined {len(defs)} ways in {stated.describe()} "
                        f"({listed}), and the dump's columns do not tell which wrote it: give the columns")
    return defs[0]


def _not_stated(stated: StatedComputes, ids: Iterable[str], file: str) -> str:
    ids = list(dict.fromkeys(ids))
    skipped = [w for i in ids for w in stated.unresolved.get(i, ())]
    why = (f" (defined with variables at {', '.join(skipped)}: the log echoes them substituted; give the log)"
           if skipped else "")
    return (f"{file}: its columns come from compute {', '.join(ids)}, which {stated.describe()} "
            f"do{'es' if len(stated.files) == 1 else ''} not define{why}")


def lammps_columns(stated: StatedComputes, header: Sequence[str], file: str) -> dict[str, str] | None:
    """``{header column: keyword}`` of a LAMMPS ``dump local`` from the computes a run states.

    Parameters
    ----------
    stated : StatedComputes
    header : sequence of str
        The dump's column names (``c_prl[1] c_prl[2] c_pl[1] ...``).
    file : str
        The dump file, for messages.

    Returns
    -------
    dict or None
        One entry per ``pair/local`` / ``property/local`` column (other computes'
        columns and ``index`` are left out); None when none of the header's computes is
        stated (the caller keeps its default).

    Raises
    ------
    DumpError
        Some of the header's computes are stated and others not, a column index beyond
        the compute's values, or several definitions of one ID.
    """
    cols = _header_computes(header)
    ids = list(dict.fromkeys(cid for _, cid, _ in cols))
    if not any(stated.definitions(cid) for cid in ids):
        return None
    missing = [cid for cid in ids if not stated.definitions(cid)]
    if missing:
        raise DumpError(_not_stated(stated, missing, file))
    out = {}
    for cid in ids:
        used = [(col, k) for col, c, k in cols if c == cid]
        width = max(k or 1 for _, k in used)
        compute = _one_definition(stated, cid, ("pair/local", "property/local"), file,
                                  fits=lambda c, w=width: len(c.values) >= w, other_styles="skip")
        if compute is None:  # another style (e.g. bond/local): not contact columns
            continue
        for col, k in used:
            index = 1 if k is None else k
            if index > len(compute.values) or (k is None and len(compute.values) != 1):
                raise DumpError(f"{file}: column {col} is not a value of compute {cid} ({compute.where}: "
                                f"{compute.style} {' '.join(compute.values)})")
            out[col] = compute.values[index - 1]
    return out


def liggghts_keywords(stated: StatedComputes, header: Sequence[str], file: str, *,
                      style: str = "pair/gran/local", width=None) -> tuple[str, ...] | None:
    """The ``compute pair/gran/local`` (or ``wall/gran/local``) keywords behind a LIGGGHTS dump.

    Parameters
    ----------
    stated : StatedComputes
    header : sequence of str
        The dump's column names: ``c_ID[1] ... c_ID[N]``, every column of one compute in order.
    file : str
        The dump file, for messages.
    style : {"pair/gran/local", "wall/gran/local"}
    width : callable, optional
        ``width(keywords) -> int or None``: the columns those keywords write (None: any
        number, with ``history``), to choose among several definitions of one ID.

    Returns
    -------
    tuple of str or None
        The keywords (an empty tuple: the compute's defaults); None when the header's
        compute is not stated.
    """
    cols = _header_computes(header)
    ids = list(dict.fromkeys(cid for _, cid, _ in cols))
    if not ids:
        return None
    if len(ids) > 1 or len(cols) != len(header) or [k for _, _, k in cols] != list(range(1, len(header) + 1)):
        if not any(stated.definitions(cid) for cid in ids):
            return None
        raise DumpError(f"{file}: the dump's columns {' '.join(header)} are not c_ID[1] ... c_ID[N] of one "
                        f"compute {style}: LIGGGHTS's groups are read in their fixed order from all of them")
    fits = None if width is None else (lambda c: width(c.values) in (None, len(header)))
    compute = _one_definition(stated, ids[0], (style,), file, fits=fits)
    if compute is None:
        if stated.unresolved.get(ids[0]):
            raise DumpError(_not_stated(stated, ids, file))
        return None
    return compute.values
