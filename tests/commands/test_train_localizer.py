"""`needle-gym train-localizer` and the localizer options of the other commands."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from needle_gym.cli import run_command
from needle_gym.localization import cnn

pytest.importorskip("torch")


def test_training_on_the_test_split_is_refused_before_any_work(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        run_command("train-localizer", ["--split", "test", "--frames", "4", "--out",
                                        str(tmp_path), "--weights", str(tmp_path / "w.pt")])
    assert err.value.code == 2
    assert "test is for the reported evaluation only" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_smoke_run_prints_its_json_and_writes_loadable_weights(tmp_path, capsys):
    weights = tmp_path / "w" / "cnn.pt"
    code = run_command("train-localizer", ["--frames", "16", "--val-frames", "8", "--epochs",
                                           "1", "--batch", "8", "--workers", "1", "--threads",
                                           "1", "--weights", str(weights), "--out",
                                           str(tmp_path / "runs"), "--json"])  # fmt: skip
    assert code == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["frames"] == 16 and out["wall_s"] > 0 and "final_val_tip_median_mm" in out
    assert json.loads(weights.with_suffix(".json").read_text())["frames"] == 16
    assert cnn.CNNLocalizer(weights).size == (160, 120)
    if out["onnx"] is None:  # the exporter is an extra: without it, the torch weights only
        return
    weights.with_suffix(".onnx").unlink()
    assert run_command("export-localizer", ["--weights", str(weights), "--json"]) == 0
    exported = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert exported["ok"] and exported["max_abs_difference"] <= 1e-4
    assert cnn.CNNLocalizer(weights, backend="onnx").backend == "onnx"


def test_exporting_missing_weights_names_the_command_that_trains_them(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        run_command("export-localizer", ["--weights", str(tmp_path / "none.pt")])
    assert err.value.code == 2 and "needle-gym train-localizer" in capsys.readouterr().err


def test_localize_with_cnn_refuses_a_video_and_names_missing_weights(tmp_path, monkeypatch,
                                                                    capsys):  # fmt: skip
    (tmp_path / "v.mp4").write_bytes(b"")
    assert run_command("localize", ["--video", str(tmp_path / "v.mp4"), "--localizer",
                                    "cnn"]) == 2  # fmt: skip
    assert "takes image files" in capsys.readouterr().err
    monkeypatch.setattr(cnn, "WEIGHTS_FILE", tmp_path / "none.pt")
    frame = tmp_path / "f.png"
    cv2.imwrite(str(frame), np.zeros((48, 64), np.uint8))
    assert run_command("localize", [str(frame), "--localizer", "cnn"]) == 2
    assert "needle-gym train-localizer" in capsys.readouterr().err
