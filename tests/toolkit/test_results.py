"""toolkit.results: outputs are whole or absent (atomic writes), also on a full disk."""

from __future__ import annotations

import errno
import json
from pathlib import Path

import numpy as np
import pytest

from toolkit.results import atomic_write, readable_log_axis, save_figure, write_json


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


@pytest.mark.parametrize("lo, hi", [(7e-3, 1.8e-2), (2.6e-4, 3.0e-4), (8e-4, 3e-2)])
def test_a_narrow_log_axis_gets_two_or_more_plain_labels(lo, hi):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.semilogy([0, 1], [lo, hi])
    readable_log_axis(ax.yaxis)
    fig.canvas.draw()
    y0, y1 = ax.get_ylim()
    shown = [t.get_text() for t, v in zip(ax.get_yticklabels(), ax.get_yticks()) if y0 <= v <= y1]
    assert len(shown) >= 2 and all(text and "10^" not in text and "times" not in text for text in shown), shown
    assert not any(t.get_text() for t in ax.get_yminorticklabels())
    plt.close(fig)


def test_a_symbolic_link_is_followed_and_stays_a_link(tmp_path):
    real = tmp_path / "runs" / "plan.json"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "latest.json"
    link.symlink_to(real)
    assert write_json(link, {"a": 1}) == link
    assert link.is_symlink() and json.loads(real.read_text()) == {"a": 1}
    assert sorted(p.name for p in real.parent.iterdir()) == ["plan.json"]  # no temporary left


def test_a_fifo_is_written_in_place_not_replaced(tmp_path):
    import os
    import stat
    import threading

    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    write_json(fifo, {"b": [1.0, 2.0]})
    reader.join(timeout=600)
    assert json.loads(got[0]) == {"b": [1.0, 2.0]}
    assert stat.S_ISFIFO(fifo.stat().st_mode)


def test_a_device_is_never_replaced_and_its_error_is_raised():
    import os
    import stat

    with pytest.raises(OSError) as err:
        write_json("/dev/full", {"c": 1})
    assert err.value.errno == errno.ENOSPC and err.value.filename == "/dev/full"  # the message names the output
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    assert not [n for n in os.listdir("/dev") if n.startswith(".full.")]


def test_dash_is_the_standard_output(capfd):
    write_json("-", {"d": 2})
    assert json.loads(capfd.readouterr().out) == {"d": 2}


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(IsADirectoryError):
        write_json(tmp_path, {"e": 3})
