"""The checkpoint is written atomically: a write cut short (a crash, a full disk) never leaves a file at the final
path, which the launcher takes as a finished run's, nor spoils the checkpoint already there."""

import os

import pytest
import safetensors.torch
import torch

from lanebus.common.bus.weights import load_checkpoint, save_checkpoint


def _partial_then_fail(tensors, filename, metadata=None):
    with open(filename, "wb") as f:
        f.write(b"\x00" * 100)  # half a file, then the disk is full
    raise OSError(28, "No space left on device")


def test_a_checkpoint_written_whole_loads_with_its_header(tmp_path):
    path = tmp_path / "checkpoint.safetensors"
    save_checkpoint(path, {"w": torch.ones(2, 3)}, {"version": 4})
    tensors, meta = load_checkpoint(path)
    assert meta == {"version": 4} and torch.equal(tensors["w"], torch.ones(2, 3))
    assert os.listdir(tmp_path) == ["checkpoint.safetensors"]


def test_a_partial_write_leaves_no_file_at_the_final_path(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.safetensors"
    monkeypatch.setattr(safetensors.torch, "save_file", _partial_then_fail)
    with pytest.raises(OSError, match="No space left"):
        save_checkpoint(path, {"w": torch.ones(2)}, {"version": 1})
    assert not path.exists() and os.listdir(tmp_path) == []  # nor a temporary file left behind


def test_a_failed_overwrite_keeps_the_checkpoint_already_there(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.safetensors"
    save_checkpoint(path, {"w": torch.zeros(2)}, {"version": 1})
    before = path.read_bytes()
    monkeypatch.setattr(safetensors.torch, "save_file", _partial_then_fail)
    with pytest.raises(OSError):
        save_checkpoint(path, {"w": torch.ones(2)}, {"version": 2})
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["checkpoint.safetensors"]


def test_an_interrupted_write_is_cleaned_up_too(tmp_path, monkeypatch):
    def interrupted(tensors, filename, metadata=None):
        open(filename, "wb").close()
        raise KeyboardInterrupt

    monkeypatch.setattr(safetensors.torch, "save_file", interrupted)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(tmp_path / "checkpoint.safetensors", {"w": torch.ones(2)}, {})
    assert os.listdir(tmp_path) == []
