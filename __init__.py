"""denoisebench: an evaluation harness for real-time path-tracing denoisers.

The repository's top-level folders (scenes/, renderer/, denoisers/, metrics/, reports/, harness/)
are this package's subpackages: pyproject.toml maps the repository root to `denoisebench`.
"""
from __future__ import annotations

from pathlib import Path

_ROOT = Path(__file__).resolve().parent


def source_checkout() -> Path | None:
    """The git checkout the package runs from (an editable install or the source tree), else None.

    An installed copy records no commit and keeps its cache in the user's cache folder; a checkout
    records its commit and keeps `cache/` in the current folder.
    """
    return _ROOT if (_ROOT / ".git").exists() and (_ROOT / "pyproject.toml").is_file() else None
