"""Result folders are published all or nothing, and a replacement killed half-way is repaired."""

from __future__ import annotations

import os
import sys

import pytest

from dualadapt.report.output import staged_folder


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


def test_a_half_deleted_replaced_folder_is_never_restored(tmp_path):
    """A replaced folder is renamed to .trash before it is deleted, so a .old is always whole: a
    kill while deleting leaves a .trash (removed), never a half-empty .old (restored)."""
    out = tmp_path / "run"
    _folder(tmp_path / ".run.old-00000002", "v2, complete")
    os.utime(tmp_path / ".run.old-00000002", (1_000_000, 1_000_000))
    _folder(tmp_path / ".run.trash-00000001", "v1, half deleted")  # newer mtime: deleting touches it
    with pytest.raises(FileExistsError):
        with staged_folder(out):
            pass
    assert (out / "metrics.json").read_text() == "v2, complete"
    assert _hidden(tmp_path) == []


def test_another_folder_whose_name_matches_a_glob_is_left_alone(tmp_path):
    _folder(tmp_path / ".run1.old-00000001", "run1's results")
    with staged_folder(tmp_path / "run[12]") as tmp:
        (tmp / "metrics.json").write_text("new")
    assert (tmp_path / "run[12]" / "metrics.json").read_text() == "new"
    assert (tmp_path / ".run1.old-00000001" / "metrics.json").read_text() == "run1's results"


def test_results_published_by_another_run_meanwhile_are_kept_and_so_are_ours(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(FileExistsError, match="another run meanwhile") as info:
        with staged_folder(out) as tmp:
            (tmp / "metrics.json").write_text("ours")
            _folder(out, "theirs")  # another run finished first
    assert (out / "metrics.json").read_text() == "theirs"
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run.conflict-")]
    assert len(kept) == 1 and (kept[0] / "metrics.json").read_text() == "ours"
    assert str(kept[0]) in str(info.value)


@pytest.mark.skipif(sys.platform == "win32", reason="no flock on Windows")
def test_repair_and_publish_wait_for_another_run_holding_the_folder_lock(tmp_path):
    """Two runs writing one folder never see each other's half-done renames: the repair and the
    publish take an exclusive lock on the parent folder."""
    import threading

    from dualadapt.report.output import folder_lock

    out = tmp_path / "run"
    done = threading.Event()

    def other_run():
        with staged_folder(out) as tmp:
            (tmp / "metrics.json").write_text("other")
        done.set()

    with folder_lock(tmp_path):
        worker = threading.Thread(target=other_run)
        worker.start()
        assert not done.wait(0.5)  # blocked on the lock
        assert not out.exists()
    worker.join(10)
    assert done.is_set() and (out / "metrics.json").read_text() == "other"


def test_time_series_written_in_workers_are_the_files_written_here(tmp_path):
    import dualadapt as da
    from dualadapt.report import output
    from dualadapt.report.output import write_run

    sc = da.paper_scenario(controllers=("dual", "ctc"), t_final=0.5)
    results = sc.run()
    formats = ["csv", "parquet"] if output.default_series_format() == "parquet" else ["csv"]
    for fmt in formats:
        write_run(tmp_path / f"here-{fmt}", sc, results, workers=1, series=fmt)
        write_run(tmp_path / f"workers-{fmt}", sc, results, workers=2, series=fmt)
        for name in ("dual", "ctc"):
            here = (tmp_path / f"here-{fmt}" / "timeseries" / f"{name}.{fmt}").read_bytes()
            if fmt == "csv":
                assert here.count(b"\n") == 502  # header + 501 samples
            assert (tmp_path / f"workers-{fmt}" / "timeseries" / f"{name}.{fmt}").read_bytes() == here
        assert (sorted(p.name for p in (tmp_path / f"workers-{fmt}" / "timeseries").iterdir())
                == [f"ctc.{fmt}", f"dual.{fmt}"])


@pytest.mark.skipif(sys.platform == "win32", reason="writers are not looked up on Windows")
def test_partial_folders_of_writers_that_are_gone_are_removed(tmp_path):
    import subprocess

    from dualadapt.report.output import _HOST

    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(done.stdout)
    mine = f".run.partial-{_HOST}-{os.getpid()}-aaaaaaaa"  # a live writer (this process)
    gone = f".run.partial-{_HOST}-{dead}-bbbbbbbb"  # a writer that has ended
    other = f".run.partial-elsewhere-{dead}-cccccccc"  # another machine's: unknown
    for name in (mine, gone, other):
        _folder(tmp_path / name, "partial")
    with staged_folder(tmp_path / "run") as tmp:
        assert tmp.name.startswith(f".run.partial-{_HOST}-{os.getpid()}-")
        (tmp / "metrics.json").write_text("new")
    assert _hidden(tmp_path) == sorted([mine, other])


def test_a_killed_run_of_another_name_leaves_no_partial_folder_behind(tmp_path):
    """The default --out is a new timestamped name each time: a later run into the same parent
    removes a dead writer's .partial of any name there."""
    import subprocess

    from dualadapt.report.output import _HOST

    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    gone = f".paper-20261222-010101.partial-{_HOST}-{int(done.stdout)}-dddddddd"
    _folder(tmp_path / gone, "partial")
    with staged_folder(tmp_path / "paper-20261222-020202") as tmp:
        (tmp / "metrics.json").write_text("new")
    assert _hidden(tmp_path) == []
