"""Result folders are published all or nothing, and a replacement killed half-way is repaired."""

from __future__ import annotations

import os

import pytest

from dualadapt.output import staged_folder


def _folder(path, text):
    path.mkdir()
    (path / "metrics.json").write_text(text)


def _hidden(tmp_path):
    return sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("."))


def test_replacement_killed_between_the_renames_restores_the_previous_results(tmp_path):
    out = tmp_path / "run"
    # what a kill after `out -> .old` and before `.partial -> out` leaves
    _folder(tmp_path / ".run.old-1234abcd", "previous")
    _folder(tmp_path / ".run.partial-5678abcd", "new, complete or not")
    with pytest.raises(FileExistsError, match="exists"):
        with staged_folder(out):  # not asked to overwrite: the restored folder is kept
            pass
    assert (out / "metrics.json").read_text() == "previous"
    # the other run's (or dead run's) partial folder is not ours to remove
    assert _hidden(tmp_path) == [".run.partial-5678abcd"]


def test_leftover_old_folders_of_a_finished_replacement_are_removed(tmp_path):
    out = tmp_path / "run"
    _folder(out, "current")
    _folder(tmp_path / ".run.old-00000001", "replaced")
    _folder(tmp_path / ".run.old-00000002", "replaced before")
    with staged_folder(out, overwrite=True) as tmp:
        (tmp / "metrics.json").write_text("newest")
    assert (out / "metrics.json").read_text() == "newest"
    assert _hidden(tmp_path) == []


def test_the_newest_of_several_old_folders_is_restored(tmp_path):
    out = tmp_path / "run"
    older, newer = tmp_path / ".run.old-aaaaaaaa", tmp_path / ".run.old-bbbbbbbb"
    _folder(older, "older")
    _folder(newer, "newer")
    os.utime(older, (1_000_000, 1_000_000))
    with pytest.raises(FileExistsError):
        with staged_folder(out):
            pass
    assert (out / "metrics.json").read_text() == "newer"
    assert _hidden(tmp_path) == []


def test_a_failure_inside_publishes_nothing_and_keeps_the_previous_folder(tmp_path):
    out = tmp_path / "run"
    _folder(out, "current")
    with pytest.raises(RuntimeError, match="boom"):
        with staged_folder(out, overwrite=True) as tmp:
            (tmp / "metrics.json").write_text("half")
            raise RuntimeError("boom")
    assert (out / "metrics.json").read_text() == "current"
    assert _hidden(tmp_path) == []
