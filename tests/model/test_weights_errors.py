"""A weights file that cannot be read says why (empty, cut off, not a PyTorch file), and ``navsvc model`` reports it
as every other command does: one ``navsvc: error:`` line, exit 2."""

from __future__ import annotations

import pytest
import torch

from model.checkpoint import load_network, read_state_dict
from model.errors import CheckpointError
from navsvc.cli import main


@pytest.fixture()
def good(tmp_path):
    path = tmp_path / "good.pt"
    torch.save({"state_dict": {"w": torch.zeros(4)}, "arch": "osfpi_s"}, path)
    return path


def _cut(good, tmp_path):
    path = tmp_path / "cut.pt"
    path.write_bytes(good.read_bytes()[:200])
    return path


@pytest.mark.parametrize("make, reason", [
    (lambda good, tmp: (tmp / "empty.pt").write_bytes(b"") and None or tmp / "empty.pt",
     r"empty\.pt: cannot read weights: the file is empty \(0 bytes\)"),
    (_cut, r"cut\.pt: cannot read weights: the file is truncated or corrupt \(200 bytes; PytorchStreamReader"),
    (lambda good, tmp: (tmp / "notes.pt").write_text("hello there") and None or tmp / "notes.pt",
     r"notes\.pt: cannot read weights: not a PyTorch file .* starts b'hell', 11 bytes"),
    (lambda good, tmp: tmp / "missing.pt", r"missing\.pt: weights file not found"),
])
def test_unreadable_weights_say_why(good, tmp_path, make, reason):
    path = make(good, tmp_path)
    with pytest.raises(CheckpointError, match=reason):
        load_network(path)


def test_read_state_dict_names_the_cause(tmp_path):
    empty = tmp_path / "empty.pth"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"cannot read checkpoint: the file is empty \(0 bytes\)"):
        read_state_dict(empty)


def test_model_export_errors_start_like_every_command(tmp_path, capsys):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    assert main(["model", "export", "--format", "onnx", "--out", str(tmp_path / "x.onnx"),
                 "--weights", str(empty)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("navsvc: error: ") and "the file is empty (0 bytes)" in err, err
    assert err.count("\n") == 0
