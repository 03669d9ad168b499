"""``navsvc eval`` reports its progress: pairs done and the running RDS, plain lines off a terminal."""

from __future__ import annotations

import logging

import pytest

from navsvc.cli import main
from tests.navsvc.eval_fixtures import write_ul14

pytestmark = pytest.mark.timeout(120)


def test_eval_progress_lines(tmp_path, caplog, capsys):
    root, _, _ = write_ul14(tmp_path / "ul14")
    caplog.set_level(logging.INFO, logger="maps.progress")
    assert main(["eval", str(root), "--localizer", "ncc", "--out", str(tmp_path / "out"), "--name", "tiny"]) == 0
    lines = [r.getMessage() for r in caplog.records if r.name == "maps.progress"]
    assert lines[0].startswith("eval tiny (ncc): 1/4 pairs (25%), running RDS "), lines
    assert lines[-1].startswith("eval tiny (ncc): 4/4 pairs (100%), running RDS ") and "took" in lines[-1], lines
    assert "median error" in lines[-1] and "\r" not in "".join(lines)
