"""Embedded defaults shipped with the project: sample data, trained weights, device profiles.

The folder is installed as the package ``assets`` so that the same lookup works from a
checkout and from a non-editable ``pip install .``.  Every package finds its files through
:func:`asset_path`; nothing builds paths relative to ``__file__`` elsewhere.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["asset_path", "ASSETS_DIR"]

ASSETS_DIR: Path = Path(str(resources.files(__name__)))


def asset_path(*parts: str) -> Path:
    """Return the path of a bundled asset, e.g. ``asset_path("devices", "profiles.json")``.

    Raises
    ------
    FileNotFoundError
        If the asset is not part of this installation; the message names the path looked for.
    """
    path = ASSETS_DIR.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"bundled asset not found: {path} (is the installation complete?)")
    return path
