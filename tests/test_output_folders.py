"""Outputs never replace what windgraph did not write: folders with a manifest, figures
recognised from their own PNG text chunk (the `reproduce --out` and `plot --out` cases)."""

import errno
import hashlib
import json

import pytest
from conftest import EXAMPLES

from windgraph.cli import main
from windgraph.errors import WindgraphError
from windgraph.io.files import (
    OUTPUT_MANIFEST,
    check_output_folder,
    is_output_of_kind,
    write_into_folder,
    write_set_into_folder,
)


def test_a_folder_output_replaces_only_what_it_recorded(tmp_path):
    write_into_folder(tmp_path, "a.md", b"first", option="--out")
    write_into_folder(tmp_path, "a.md", b"second", option="--out")  # its own: replaced
    assert (tmp_path / "a.md").read_bytes() == b"second"
    recorded = json.loads((tmp_path / OUTPUT_MANIFEST).read_text())["files"]
    assert set(recorded) == {"a.md"}
    (tmp_path / "a.md").write_bytes(b"edited by the user")  # changed since: the user's now
    with pytest.raises(WindgraphError, match="changed since"):
        write_into_folder(tmp_path, "a.md", b"third", option="--out")
    assert (tmp_path / "a.md").read_bytes() == b"edited by the user"
    (tmp_path / "b.md").write_bytes(b"the user's")  # never recorded
    with pytest.raises(WindgraphError, match=r"b\.md"):
        check_output_folder(tmp_path, ["b.md"], option="--out")


def _folder(path):
    """Every file of a folder (the manifest included) and its bytes."""
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


def _is_plan(name):
    return name.startswith("uav-")


def _fill_the_disk_at(name, monkeypatch):
    """Make writing the temporary file of ``name`` fail as a full disk does."""
    from windgraph.io import files

    real = files._temporary_beside

    def full_disk(path, write):
        if path.name == name:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, write)

    monkeypatch.setattr(files, "_temporary_beside", full_disk)


def test_a_set_of_outputs_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    """A failure while writing the third file of a set (a full disk) changes nothing: the
    earlier set's files and manifest stay as they were, no temporary file is left, and
    the error names the file."""
    from windgraph.io import files

    first = {"uav-0.plan": b"plan 0", "uav-1.plan": b"plan 1", "map.png": b"map 1"}
    write_set_into_folder(tmp_path, first, option="--export", retire=_is_plan)
    before = _folder(tmp_path)
    real = files._temporary_beside
    _fill_the_disk_at("map.png", monkeypatch)
    second = {"uav-0.plan": b"plan 0'", "uav-1.plan": b"plan 1'", "map.png": b"map 2"}
    with pytest.raises(WindgraphError, match=r"writing 'map\.png' into .* failed \(No space "
                                             r"left on device\); nothing in the folder was "
                                             r"changed"):
        write_set_into_folder(tmp_path, second, option="--export", retire=_is_plan)
    assert _folder(tmp_path) == before
    monkeypatch.setattr(files, "_temporary_beside", real)
    write_set_into_folder(tmp_path, second, option="--export", retire=_is_plan)
    after = _folder(tmp_path)
    assert {k: v for k, v in after.items() if k != OUTPUT_MANIFEST} == second
    recorded = json.loads(after[OUTPUT_MANIFEST])["files"]
    assert recorded == {k: hashlib.sha256(v).hexdigest() for k, v in second.items()}


def test_a_failed_set_into_a_new_folder_leaves_no_folder(tmp_path, monkeypatch):
    """Writing a set into a folder that does not exist yet: a failure removes the folders
    it made, so nothing is left (the error says nothing was written)."""
    _fill_the_disk_at("b.png", monkeypatch)
    out = tmp_path / "new" / "out"
    with pytest.raises(WindgraphError, match=r"failed \(No space left on device\); nothing "
                                             r"was written$"):
        write_set_into_folder(out, {"a.plan": b"a", "b.png": b"b"}, option="--export")
    assert list(tmp_path.iterdir()) == []


def test_a_smaller_set_removes_its_own_stale_files_and_keeps_the_users(tmp_path):
    """A set of fewer plans removes the earlier set's plans it does not rewrite when they
    are unchanged (windgraph's own), keeps one the user edited (no longer recorded), and
    never touches files of another kind or of the user's."""
    write_set_into_folder(tmp_path, {f"uav-{i}.plan": f"plan {i}".encode() for i in range(4)}
                          | {"map.png": b"map"}, option="--export", retire=_is_plan)
    (tmp_path / "uav-3.plan").write_bytes(b"edited by the user")
    (tmp_path / "notes.txt").write_bytes(b"the user's")
    write_set_into_folder(tmp_path, {"uav-0.plan": b"new 0", "uav-1.plan": b"new 1"},
                          option="--export", retire=_is_plan)
    assert _folder(tmp_path).keys() == {OUTPUT_MANIFEST, "uav-0.plan", "uav-1.plan",
                                        "uav-3.plan", "map.png", "notes.txt"}
    assert (tmp_path / "uav-3.plan").read_bytes() == b"edited by the user"
    recorded = json.loads((tmp_path / OUTPUT_MANIFEST).read_text())["files"]
    assert set(recorded) == {"uav-0.plan", "uav-1.plan", "map.png"}  # map: not retired
    with pytest.raises(WindgraphError, match=r"uav-3\.plan"):  # the user's now
        write_set_into_folder(tmp_path, {"uav-3.plan": b"x"}, option="--export",
                              retire=_is_plan)


def test_a_broken_manifest_is_refused(tmp_path):
    (tmp_path / OUTPUT_MANIFEST).write_text("not json")
    with pytest.raises(WindgraphError, match="not a windgraph output manifest"):
        check_output_folder(tmp_path, ["x"], option="--out")


def test_reproduce_refuses_a_folder_holding_the_users_report(tmp_path, capsys):
    (tmp_path / "report.md").write_text("my notes")
    assert main(["reproduce", "--out", str(tmp_path)]) == 2  # refused before any work
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("windgraph: error: --out:")
    assert (tmp_path / "report.md").read_text() == "my notes"


@pytest.mark.needs_matplotlib
def test_plot_replaces_its_own_figure_and_nothing_else(tmp_path, capsys):
    photo = tmp_path / "photo.png"
    photo.write_bytes(b"\x89PNG\r\n\x1a\n a photo")
    assert main(["plot", str(EXAMPLES / "time_s4.toml"), "--out", str(photo)]) == 2
    assert photo.read_bytes() == b"\x89PNG\r\n\x1a\n a photo"
    out = tmp_path / "routes.png"
    assert main(["plot", str(EXAMPLES / "time_s4.toml"), "--out", str(out)]) == 0
    assert is_output_of_kind(out, "figure-png")
    assert main(["plot", str(EXAMPLES / "time_s4.toml"), "--out", str(out)]) == 0
    capsys.readouterr()


def test_a_signal_while_the_set_is_renamed_in_lands_after_it(tmp_path, monkeypatch):
    """SIGTERM (or Ctrl-C) between two renames left the new plans beside the old map and
    the old fleet's stale plans under the old manifest: a mixed set, and every later
    export refused the folder ("was not written by windgraph"). The signal now takes
    effect once the whole set, its manifest and the stale plans' removal are done."""
    import os
    import signal

    from windgraph.io import files

    class Stop(BaseException):
        pass

    def stop(signum, frame):
        raise Stop

    first = {f"uav-{i}.plan": f"plan {i}".encode() for i in range(4)} | {"map.png": b"map"}
    write_set_into_folder(tmp_path, first, option="--export", retire=_is_plan)
    real = os.replace
    renamed = []

    def replace_then_signal(src, dst):
        real(src, dst)
        renamed.append(os.path.basename(dst))
        if len(renamed) == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(files.os, "replace", replace_then_signal)
    previous = signal.signal(signal.SIGTERM, stop)
    try:
        second = {"uav-0.plan": b"new 0", "uav-1.plan": b"new 1", "map.png": b"map 2"}
        with pytest.raises(Stop):
            write_set_into_folder(tmp_path, second, option="--export", retire=_is_plan)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert renamed == ["uav-0.plan", "uav-1.plan", "map.png", files.OUTPUT_MANIFEST]
    after = _folder(tmp_path)
    assert {k: v for k, v in after.items() if k != files.OUTPUT_MANIFEST} == second
    recorded = json.loads(after[files.OUTPUT_MANIFEST])["files"]
    assert recorded == {k: hashlib.sha256(v).hexdigest() for k, v in second.items()}
    monkeypatch.setattr(files.os, "replace", real)
    write_set_into_folder(tmp_path, second, option="--export", retire=_is_plan)  # its own
