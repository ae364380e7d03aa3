"""scripts/compare_weights.py: the replay record docs/models.md tables (bit-exact or not)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_weights.py"


def _script():
    spec = importlib.util.spec_from_file_location("compare_weights", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(monkeypatch, *argv: str) -> int:
    monkeypatch.setattr(sys, "argv", ["compare_weights.py", *argv])
    return _script().main()


def _save(path: Path, key: str, w: torch.Tensor, thresholds: dict | None = None) -> str:
    blob = {key: {"a.weight": w, "a.bias": torch.zeros(2)}}
    if thresholds is not None:
        blob["thresholds"] = thresholds
    torch.save(blob, path)
    return str(path)


@pytest.mark.parametrize("key", ["state", "state_dict"])
def test_equal_files_are_recorded_as_bit_exact(tmp_path, monkeypatch, key):
    w = torch.arange(6.0).reshape(2, 3)
    a = _save(tmp_path / "shipped.pt", key, w, {"Mug": 0.4})
    b = _save(tmp_path / "replayed.pt", key, w.clone(), {"Mug": 0.4})
    out = tmp_path / "rep.json"
    assert _run(monkeypatch, a, b, "--name", "m", "--command", "c", "--out", str(out)) == 0
    entry = json.loads(out.read_text())["m"]
    assert (entry["tensors"], entry["tensors_equal"], entry["max_abs_diff"]) == (2, 2, 0.0)
    assert entry["thresholds_equal"] is True and entry["shipped"] == "shipped.pt"


def test_a_different_tensor_and_threshold_are_counted(tmp_path, monkeypatch):
    w = torch.arange(6.0).reshape(2, 3)
    a = _save(tmp_path / "shipped.pt", "state_dict", w, {"Mug": 0.4})
    b = _save(tmp_path / "replayed.pt", "state_dict", w + 0.25, {"Mug": 0.45})
    out = tmp_path / "rep.json"
    assert _run(monkeypatch, a, b, "--name", "m", "--command", "c", "--out", str(out)) == 0
    entry = json.loads(out.read_text())["m"]
    assert entry["tensors_equal"] == 1 and entry["max_abs_diff"] == pytest.approx(0.25)
    assert entry["thresholds_equal"] is False


def test_not_a_weights_file_names_the_file(tmp_path, monkeypatch):
    bad = tmp_path / "bad.pt"
    torch.save({"weights": {}}, bad)
    with pytest.raises(SystemExit, match="bad.pt: not a vista_mani weights file"):
        _run(monkeypatch, str(bad), str(bad), "--name", "m", "--command", "c")
