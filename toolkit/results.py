"""Results as files a person can open, written whole or not at all.

Every output goes through :func:`atomic_write`: a regular file is written to a temporary
file beside it and renamed over it, so an interrupted run or a full disk never leaves a
truncated JSON, PNG or HTML file behind (the rename is atomic on POSIX file systems). A
symbolic link is followed (the file it names is replaced, the link stays); anything else
that exists (a device such as ``/dev/stdout``, a FIFO) is written in place, never replaced;
``-`` is the standard output.
"""

from __future__ import annotations

import errno
import json
import os
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write", "output_path", "readable_log_axis", "save_figure", "write_json", "written_in_place"]


def output_path(path: str | Path) -> Path:
    """The path an output option names: ``-`` is the standard output (``/dev/stdout``)."""
    return Path("/dev/stdout") if str(path) == "-" else Path(path).expanduser()


def written_in_place(path: Path) -> bool:
    """Whether :func:`atomic_write` writes ``path`` itself instead of renaming a new file over
    it: a stream (``/dev/…``, ``/proc/self/fd/…``, whatever file is behind it), or anything that
    exists and is neither a regular file nor a folder (a device, a FIFO)."""
    if path.absolute().parts[1:2] in (("dev",), ("proc",)):
        return True
    return path.exists() and not path.is_dir() and not stat.S_ISREG(path.stat().st_mode)


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    Parent folders are created. On any failure (including KeyboardInterrupt) the temporary
    file is removed and ``path`` is left as it was. A symbolic link is followed; a device or
    a FIFO (or ``-``, the standard output) gets ``write(path)`` itself. Returns ``path``.
    """
    given = output_path(path)
    if given.is_dir():
        raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(given))
    if written_in_place(given):
        try:
            write(given)  # a device or a FIFO: renaming over it would replace it with a plain file
        except OSError as exc:
            if exc.filename is not None:
                raise
            raise type(exc)(exc.errno, exc.strerror, str(given)) from exc  # say which output failed
        return given
    target = given.resolve() if given.is_symlink() else given
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp{target.suffix}")
    try:
        write(tmp)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return given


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


def readable_log_axis(axis: Any) -> None:
    """Plain tick labels (1, 2 and 5 x 10^k; more for a range under a decade) on a log axis
    (a matplotlib ``ax.xaxis`` or ``ax.yaxis``) that spans less than two decades, where
    matplotlib's own labels a single tick or writes its minor ticks over each other; call it
    once the data is drawn."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    if axis.get_scale() != "log":
        return
    ax = axis.axes
    lo, hi = sorted(ax.get_ylim() if axis is ax.yaxis else ax.get_xlim())  # the limits after autoscaling
    if not (lo > 0 and hi > lo) or np.log10(hi / lo) >= 2:
        return
    decades = np.log10(hi / lo)  # a narrower range takes more ticks per decade, to show two or more
    subs = (1.0, 2.0, 5.0) if decades >= 1 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0) if decades >= 0.4 else np.arange(1.0, 10.0)
    axis.set_major_locator(LogLocator(subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())
