"""The per-frame progress bar on stderr (the bare iterable when progress is off)."""
from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(iterable, total: int, desc: str, enabled: bool):
    if not enabled:
        return iterable

    return tqdm(iterable, total=total, desc=desc, unit="frame", leave=False, dynamic_ncols=True, file=sys.stderr)


def run_bar(total: int, enabled: bool):
    """The whole run's bar: one step per method and sequence, with the time to go (None when off)."""
    if not enabled or total < 1:
        return None
    return tqdm(total=total, desc="run", unit="method", leave=False, dynamic_ncols=True, file=sys.stderr,
                bar_format="{desc}: {n}/{total} method runs |{bar}| {elapsed} elapsed, about {remaining} to go")
