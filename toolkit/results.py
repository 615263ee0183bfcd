"""Results as files a person can open, written whole or not at all.

Every output goes through :func:`atomic_write`: the content is written to a temporary file
beside the target and renamed over it, so an interrupted run or a full disk never leaves a
truncated JSON, PNG or HTML file behind (the rename is atomic on POSIX file systems).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write", "save_figure", "write_json"]


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    Parent folders are created. On any failure (including KeyboardInterrupt) the temporary
    file is removed and ``path`` is left as it was.
    """
    path = Path(path).expanduser()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def write_json(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` as indented JSON (NumPy arrays as lists); returns the path."""
    text = json.dumps(payload, indent=1, default=_default) + "\n"
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def save_figure(fig: Any, path: str | Path, title: str | None = None, *, dpi: int = 100) -> Path:
    """The end of every plot: optional title, tight layout, the image at ``path`` (its
    suffix gives the format), figure closed."""
    import matplotlib.pyplot as plt

    try:
        if title:
            fig.suptitle(title)
        if fig.get_layout_engine() is None:  # a constrained layout arranges itself
            fig.tight_layout()
        fmt = Path(path).suffix.lstrip(".").lower() or "png"
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt))
    finally:
        plt.close(fig)
