"""Outputs never replace what windgraph did not write: folders with a manifest, figures
recognised from their own PNG text chunk (the `reproduce --out` and `plot --out` cases)."""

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
