"""`needle-gym localize`: exit codes, one line on bad input, overlays and the JSON line."""

from __future__ import annotations

import json

import cv2
import pytest

from needle_gym.cli import run_command
from needle_gym.commands import localize
from needle_gym.paper.localizer_accuracy import make_case, render_case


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


@pytest.mark.parametrize("roi", ["1,2,3", "a,b,c,d", "0,0,-4,10"])
def test_a_wrong_roi_string_exits_2_with_one_line(roi, capsys):
    assert localize.main([".", "--roi", roi], prog="needle-gym localize") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "roi" in err[0]


def test_out_writes_the_json_and_a_csv_of_the_same_rows_beside_it(tmp_path, capsys):
    (tmp_path / "f").mkdir()
    cases = [make_case(i, seed=3) for i in range(5)]
    for case in (cases[0], cases[4]):  # one in plane, one needle-free
        img, _, _ = render_case(case)
        cv2.imwrite(str(tmp_path / "f" / f"{case['i']}.png"), img)
    out_dir = tmp_path / "ov"
    extra = tmp_path / "elsewhere.csv"
    assert run_command("localize", [str(tmp_path / "f"), "--angle", str(cases[0]["angle_deg"]),
                                    "--out", str(out_dir), "--csv", str(extra), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert json.loads((out_dir / "results.json").read_text()) == summary
    lines = (out_dir / "results.csv").read_text().splitlines()
    assert extra.read_text().splitlines() == lines
    assert lines[0].split(",")[:6] == ["file", "detected", "tip_x_px", "tip_y_px", "angle_deg",
                                       "confidence"]
    found, free = summary["results"]
    assert found["detected"] and found["confidence"] > 0 and lines[1].startswith("0.png,1,")
    assert not free["detected"] and free["confidence"] == 0 and free["reason"]
    assert lines[2].startswith("4.png,0,,,,0.0,") and lines[2].endswith(free["reason"])


def test_a_given_roi_is_used_for_every_frame(tmp_path, capsys):
    (tmp_path / "f").mkdir()
    case = make_case(0, seed=3)
    img, truth, _ = render_case(case)
    cv2.imwrite(str(tmp_path / "f" / "0.png"), img)
    tx, ty = (int(v) for v in truth.visible_tip_px)
    away = f"{min(tx + 60, 500)},{min(ty + 60, 380)},120,90"  # beside the needle, not on it
    assert localize.main([str(tmp_path / "f"), "--angle", str(case["angle_deg"]), "--roi", away,
                          "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["roi"] == [int(v) for v in away.split(",")]
    assert not summary["results"][0]["detected"]
