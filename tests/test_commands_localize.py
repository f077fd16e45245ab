"""`needle-gym localize`: exit codes, one line on bad input, overlays and the JSON line."""

from __future__ import annotations

import json

import cv2
import pytest

from needle_gym.cli import run_command
from needle_gym.commands import localize
from needle_gym.evaluation.localizer import make_case, render_case


def test_missing_path_exits_2_with_one_line(capsys):
    assert localize.main(["/no/such/folder"], prog="needle-gym localize") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["needle-gym localize: no such file or folder: /no/such/folder"]


@pytest.mark.parametrize("argv", [[], ["--video", "/no/such.mp4"], [".", "--bins", "0"],
                                  [".", "--tip-level", "7"]])
def test_bad_options_exit_2(argv, capsys):
    assert localize.main(argv) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_folder_with_ground_truth_writes_overlays_and_one_json_line(tmp_path, capsys):
    (tmp_path / "f").mkdir()
    truth, csv = {}, ["image,tip_x_px,tip_y_px"]
    for i in (0, 1):  # the first two cases are in plane
        img, t, _ = render_case(make_case(i, seed=3))
        truth[f"{i}.png"] = t.visible_tip_px
        cv2.imwrite(str(tmp_path / "f" / f"{i}.png"), img)
        csv.append(f"{i}.png,{t.visible_tip_px[0]},{t.visible_tip_px[1]}")
    (tmp_path / "truth.csv").write_text("\n".join(csv))
    out_dir = tmp_path / "ov"
    code = run_command("localize", [str(tmp_path / "f"), "--ground-truth",
                                    str(tmp_path / "truth.csv"), "--out", str(out_dir), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["total"] == 2 and summary["detected"] == 2
    assert [r["file"] for r in summary["results"]] == sorted(truth)
    for name in truth:
        overlay = cv2.imread(str(out_dir / name.replace(".png", "_overlay.png")))
        assert overlay.shape == (480, 640, 3)
        assert (overlay[..., 1] > 200).any()  # the green ground-truth cross


def test_help_shows_the_defaults(capsys):
    with pytest.raises(SystemExit) as exc:
        localize.main(["--help"], prog="needle-gym localize")
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: needle-gym localize") and "(default: 4)" in out
