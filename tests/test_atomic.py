"""Atomic writes: a failed write leaves the old file and no temporary behind."""

from __future__ import annotations

import pytest
from matplotlib.figure import Figure

from jose_gym.atomic import atomic_savefig, atomic_write, atomic_write_text


def _line_figure() -> Figure:
    figure = Figure(figsize=(2, 2))
    figure.subplots().plot([0, 1], [1, 0])
    return figure


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = atomic_write_text(tmp_path / "table.md", "old")

    def crash(file):
        file.write(b"half of the new")
        raise RuntimeError("disk gone")

    with pytest.raises(RuntimeError, match="disk gone"):
        atomic_write(target, crash)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.md"]


def test_atomic_savefig_writes_the_format_its_suffix_names(tmp_path):
    figure = _line_figure()
    assert atomic_savefig(figure, tmp_path / "a.png", dpi=40).read_bytes()[:4] == b"\x89PNG"
    assert atomic_savefig(figure, tmp_path / "a.pdf").read_bytes()[:4] == b"%PDF"
    assert b"<svg" in atomic_savefig(figure, tmp_path / "a.svg").read_bytes()[:400]


def test_atomic_savefig_failure_keeps_the_old_figure(tmp_path):
    target = atomic_savefig(_line_figure(), tmp_path / "curves.png", dpi=40)
    before = target.read_bytes()
    with pytest.raises(ValueError, match="Format 'nope' is not supported"):
        atomic_savefig(_line_figure(), tmp_path / "curves.nope")
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.png"]


def test_atomic_savefig_without_a_suffix_says_to_add_one(tmp_path):
    with pytest.raises(ValueError, match=r"no suffix .* add \.png"):
        atomic_savefig(_line_figure(), tmp_path / "curves")
