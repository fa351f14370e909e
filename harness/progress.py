"""The per-frame progress bar on stderr (the bare iterable when progress is off)."""
from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(iterable, total: int, desc: str, enabled: bool):
    if not enabled:
        return iterable

    return tqdm(iterable, total=total, desc=desc, unit="frame", leave=False, dynamic_ncols=True, file=sys.stderr)
