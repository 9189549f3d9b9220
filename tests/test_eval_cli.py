"""`a2j evaluate` and `a2j compare` end to end, on generated files and the reference files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.cli import main
from a2j.data.specs import get_spec
from a2j.evaluation.predictions import write_uvd_txt
from a2j.evaluation.tables import default_method_name, parse_methods


def _icvl_files(tmp_path, offsets_mm):
    """Ground truth and one prediction per 3D offset (mm); returns (gt path, [pred paths])."""
    spec = get_spec("icvl")
    rng = np.random.default_rng(0)
    gt = np.stack([rng.uniform(100, 220, (30, 16)), rng.uniform(60, 180, (30, 16)),
                   rng.uniform(300, 500, (30, 16))], axis=-1)
    write_uvd_txt(tmp_path / "gt.txt", gt)
    paths = []
    for i, off in enumerate(offsets_mm):
        pred = xyz_to_uvd(uvd_to_xyz(gt, spec.intrinsics) + off, spec.intrinsics)
        paths.append(tmp_path / f"CVPR99_ICVL_method_{i}.txt")
        write_uvd_txt(paths[-1], pred)
    return tmp_path / "gt.txt", paths


def test_evaluate_json_keys(tmp_path, capsys):
    gt, (pred,) = _icvl_files(tmp_path, [(0.0, 0.0, 5.0)])
    out = tmp_path / "metrics.json"
    assert main(["evaluate", "--dataset", "icvl", str(pred), str(gt), "--json", str(out)]) == 0
    assert "mean error            5.000 mm" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["mean_error_mm"] == pytest.approx(5.0, abs=1e-4)
    assert list(data["per_joint_error_mm"])[:2] == ["palm", "thumb root"]
    assert data["success_rate"]["4"] == 0.0 and data["success_rate"]["6"] == 1.0


def test_evaluate_reports_bad_input_with_file_and_line(tmp_path, capsys):
    gt, (pred,) = _icvl_files(tmp_path, [(0.0, 0.0, 5.0)])
    lines = pred.read_text().splitlines()
    lines[6] = lines[6].replace(" ", " x ", 1)
    pred.write_text("\n".join(lines) + "\n")
    assert main(["evaluate", "--dataset", "icvl", str(pred), str(gt)]) == 2
    err = capsys.readouterr().err
    assert f"{pred}: line 7 has 49 numbers" in err
    assert main(["evaluate", "--dataset", "icvl2", str(pred), str(gt)]) == 2
    assert "unknown dataset 'icvl2'" in capsys.readouterr().err


def test_compare_writes_sorted_tables_and_figures(tmp_path, capsys):
    gt, preds = _icvl_files(tmp_path, [(0, 0, 9.0), (0, 3.0, 0), (6.0, 0, 0)])
    out = tmp_path / "report"
    args = ["compare", "--dataset", "icvl", "--ground-truth", str(gt), f"mine={preds[0]}", str(preds[1]),
            str(preds[2]), "--out", str(out), "--highlight", "mine"]
    assert main(args) == 0
    md = (out / "report.md").read_text()
    order = [line.split("|")[2].strip().strip("*") for line in md.splitlines() if line.startswith("| 1 ")
             or line.startswith("| 2 ") or line.startswith("| 3 ")][:3]
    assert order == ["method 1", "method 2", "mine"]  # 3, 6, 9 mm: best first
    assert "| 1 | method 1 | **3.000** |" in md and "SR ≤10 mm (%)" in md
    # rank, method and file left-aligned; mean error and the four success rates right-aligned
    assert "|---|---|---:|---:|---:|---:|---:|---|" in md.splitlines()
    results = json.loads((out / "results.json").read_text())
    assert results["mine"]["mean_error_mm"] == pytest.approx(9.0, abs=1e-4)
    for name in ("success_rate.png", "per_joint_error.png", "mean_error.png"):
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape[0] > 300 and image.shape[1] > 600, name
    with pytest.raises(ValueError, match="--highlight 'nobody'"):
        from a2j.evaluation.report import compare

        compare("icvl", gt, parse_methods([str(preds[1])]), out, highlight=["nobody"])


def test_compare_on_published_icvl_predictions(reference_dir, tmp_path):
    from a2j.evaluation.report import compare

    folder = reference_dir / "icvl" / "predictions"
    files = [folder / f for f in ("ICCV19_ICVL_A2J.txt", "ECCV18_ICVL_Point-to-Point.txt",
                                  "CVPR18_ICVL_V2V_PoseNet.txt")]
    paths = compare("icvl", reference_dir / "icvl" / "groundtruth_uvd.txt", parse_methods(map(str, files)), tmp_path)
    md = paths["markdown"].read_text()
    rows = [line for line in md.splitlines() if line[:4] in ("| 1 ", "| 2 ", "| 3 ")][:3]
    assert [r.split("|")[2].strip() for r in rows] == ["V2V PoseNet", "Point-to-Point", "A2J"]
    assert "6.461" in rows[2] and "6.328" in rows[1] and "**6.284**" in rows[0]


def test_default_method_names_and_duplicates():
    assert default_method_name("ICCV19_NYU_A2J.txt") == "A2J"
    assert default_method_name("x/CVPR18_ICVL_V2V_PoseNet.txt") == "V2V PoseNet"
    assert default_method_name("ArXiv_NYU_TriHorn_Net.txt") == "TriHorn Net"
    assert default_method_name("CVPR14_LRF_Results.txt") == "LRF Results"
    assert default_method_name("my_predictions.txt") == "my_predictions"
    assert parse_methods(["ours=/tmp/a.txt"]) == [("ours", __import__("pathlib").Path("/tmp/a.txt"))]
    with pytest.raises(ValueError, match="method name 'A2J' is used for both"):
        parse_methods(["a/ICCV19_NYU_A2J.txt", "b/ICCV19_NYU_A2J.txt"])
