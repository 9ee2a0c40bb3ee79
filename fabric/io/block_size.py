"""How many snapshots a conversion reads, assembles and writes at a time, when not told.

A block's cost has a part per block (opening its files, building one dataset, one summary,
one archive write: about 0.1-0.2 s of Python and library calls) and a part per
contact-snapshot (parsing, gathering, compressing: a few microseconds each). Few contacts a
snapshot want long blocks, or the part per block dominates (a 1 GB series of ~460 contacts a
snapshot converts in 31 s at 64 snapshots a block, 22 s at 256: benchmarks/results/end_to_end.md);
many contacts want short ones, or a block no longer fits in memory (a block holds its
contact-snapshots about four times over while it is assembled: ~1.3 kB each).

:func:`auto_block` sizes a block to about :data:`CONTACT_SNAPSHOTS` contact-snapshots,
from the first snapshot's counts, between 1 and :data:`MOST` snapshots. It is a function
of the series alone (its first files), so every range of a conversion, and a resumed
conversion, cut the series the same way.
"""

from __future__ import annotations

import re

from .dump_text import open_stream

__all__ = ["CONTACT_SNAPSHOTS", "MOST", "YADE_BLOCK", "auto_block", "first_count"]

#: Contact-snapshots a block holds, about (~170 MB while it is assembled).
CONTACT_SNAPSHOTS = 1 << 17
#: Snapshots a block holds at most: past it the part per block is below 5 % of the block's
#: cost, and blocks get too few to share among workers.
MOST = 256
#: YADE's snapshots are read whole, one file each: blocks of this many.
YADE_BLOCK = 64
#: Contacts a particle has, counted once a pair, in a dense packing (coordination ~6): the
#: contact count expected where the first snapshot has fewer (a packing not yet formed).
PAIRS_PER_PARTICLE = 3

_COUNT = re.compile(rb"ITEM: NUMBER OF [A-Z ]+\n\s*(\d+)")


def first_count(path: str, limit: int = 1 << 16) -> int | None:
    """The count after the first ``ITEM: NUMBER OF ATOMS`` / ``ENTRIES`` of a dump (plain or
    compressed), from its first ``limit`` bytes; None if there is none."""
    with open_stream(path) as f:
        match = _COUNT.search(f.read(limit))
    return int(match.group(1)) if match else None


def auto_block(engine: str, atoms_files, contacts_files) -> int:
    """Snapshots per block for a series whose first particle and contact dumps are the first
    of ``atoms_files`` and ``contacts_files``: about :data:`CONTACT_SNAPSHOTS` contacts a
    block, counting at least :data:`PAIRS_PER_PARTICLE` contacts a particle, in [1, :data:`MOST`].
    YADE: :data:`YADE_BLOCK`."""
    if engine == "yade" or not atoms_files or not contacts_files:
        return YADE_BLOCK
    counts = [first_count(str(contacts_files[0])) or 0,
              PAIRS_PER_PARTICLE * (first_count(str(atoms_files[0])) or 0)]
    return int(min(MOST, max(1, CONTACT_SNAPSHOTS // max(1, *counts))))
