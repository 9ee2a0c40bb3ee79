"""What the readers do with damaged input: one policy for every engine and file layout.

- An **incomplete last snapshot** (the data end inside it: a run still writing its last
  file, a copy cut short) is dropped with a warning naming the file, the step and the
  lines; ``strict=True`` (``fabric convert --strict``) makes it an error.
- A **damaged snapshot before the end** of the series (cut short with more of the series
  after it, corrupt compressed data, headers or rows that do not parse, a count that does
  not match its rows) is an error; ``skip_bad=True`` (``--skip-bad``) skips it with a
  warning.

"Last" means that nothing of the series comes after it: a later step, or, where the step
cannot be read (an empty file, a file cut inside its first header), a later file in name
order with numbers compared as numbers (``atoms_999`` before ``atoms_1000``).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

#: Shown where a damaged snapshot is an error.
SKIP_HINT = "skip_bad=True (fabric convert --skip-bad) skips a damaged snapshot with a warning"


@dataclass(frozen=True)
class Damage:
    """One damaged snapshot (or file).

    Attributes
    ----------
    what : str
        What was found, starting with ``file:line`` (or the file).
    cut : bool
        The data end inside it (a truncation); False: corrupt data.
    last : bool
        Nothing of the series comes after it.
    lost : str
        What dropping it loses (e.g. ``"84 lines from line 1 on"``), if known.
    """

    what: str
    cut: bool
    last: bool
    lost: str = ""


def natural_key(name: str) -> list:
    """Sort key of a file name with its digit runs compared as numbers."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", str(name))]


def settle(damages: Iterable[Damage], *, strict: bool, skip_bad: bool, error: type[Exception],
           warning: type[Warning], stacklevel: int = 2) -> None:
    """Apply the policy (module docstring): raise ``error`` for the first damage the
    options do not allow, else warn once for an incomplete last snapshot and once for
    all skipped ones."""
    dropped, skipped = [], []
    for d in damages:
        lost = f": {d.lost}" if d.lost else ""
        if d.cut and d.last:
            if strict:
                raise error(f"{d.what}{lost} (strict=True, fabric convert --strict: an incomplete last snapshot "
                            "is an error, else a warning)")
            dropped.append(d)
        elif skip_bad:
            skipped.append(d)
        else:
            later = " before the end of the series" if d.cut else ""
            raise error(f"{d.what}{lost}: a damaged snapshot{later}; {SKIP_HINT}")
    for d in dropped:
        warnings.warn(f"{d.what}; dropped {d.lost or 'it'} and kept the complete snapshots (a run still writing? "
                      "strict=True makes this an error)", warning, stacklevel=stacklevel + 1)
    if skipped:
        shown = "; ".join(d.what + (f" ({d.lost})" if d.lost else "") for d in skipped[:5])
        shown += f"; and {len(skipped) - 5} more" if len(skipped) > 5 else ""
        warnings.warn(f"skipped {len(skipped)} damaged snapshot(s) (skip_bad=True): {shown}", warning,
                      stacklevel=stacklevel + 1)
