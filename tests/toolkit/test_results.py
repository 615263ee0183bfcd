"""toolkit.results: outputs are whole or absent (atomic writes), also on a full disk."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import numpy as np
import pytest

from toolkit.results import atomic_write, save_figure, write_json


def _full_disk(tmp: Path) -> None:
    tmp.write_text('{"x": [1, 2, ')  # part of the content reached the disk
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_failed_write_leaves_neither_a_partial_file_nor_a_temporary(tmp_path):
    target = tmp_path / "out" / "result.json"
    with pytest.raises(OSError, match="No space left"):
        atomic_write(target, _full_disk)
    assert list(target.parent.iterdir()) == []


def test_a_failed_write_keeps_the_previous_file(tmp_path):
    target = write_json(tmp_path / "result.json", {"x": np.arange(3)})
    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, lambda tmp: (tmp.write_text("{"), (_ for _ in ()).throw(KeyboardInterrupt())))
    assert json.loads(target.read_text()) == {"x": [0, 1, 2]} and len(list(tmp_path.iterdir())) == 1


def test_figures_are_written_whole_in_the_format_of_their_suffix(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for suffix, magic in ((".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        path = save_figure(fig, tmp_path / f"fig{suffix}", "a title")
        assert path.read_bytes().startswith(magic)
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".pdf", ".png", ".svg"]
