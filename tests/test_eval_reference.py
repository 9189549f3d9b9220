"""The published numbers (A2J.md §8, paper Tables 2-4) from the published prediction files."""

from __future__ import annotations

import re

import pytest

from a2j.cli import main
from a2j.evaluation import evaluate_files

# (dataset, prediction file, published mean error in mm as printed in the paper / spec)
PUBLISHED_MM = [
    ("nyu", "ICCV19_NYU_A2J.txt", "8.61"),
    ("nyu", "ECCV18_NYU_Point-to-Point.txt", "9.045"),
    ("nyu", "CVPR18_NYU_HandPointNet.txt", "10.54"),
    ("nyu", "CVPR18_NYU_denseReg.txt", "10.214"),
    ("nyu", "ICCVW17_NYU_DeepPrior++.txt", "12.238"),
    ("nyu", "NEUCOM18_NYU_Pose_REN.txt", "11.81"),  # Table 2
    ("nyu", "JVCI18_NYU_REN_9x6x6.txt", "12.69"),
    ("nyu", "ICIP17_NYU_REN_4x6x6.txt", "13.39"),
    ("nyu", "IJCV16_NYU_LieX.txt", "14.51"),
    ("nyu", "IJCAI16_NYU_DeepModel.txt", "17.04"),
    ("icvl", "ICCV19_ICVL_A2J.txt", "6.461"),
    ("icvl", "ECCV18_ICVL_Point-to-Point.txt", "6.328"),
    ("icvl", "CVPR18_ICVL_V2V_PoseNet.txt", "6.284"),  # spec §8; the paper's Table 3 prints 6.286
    ("icvl", "CVPR18_ICVL_HandPointNet.txt", "6.935"),
    ("icvl", "NEUCOM18_ICVL_Pose_REN.txt", "6.79"),  # Table 3
    ("icvl", "JVCI18_ICVL_REN_9x6x6.txt", "7.31"),
    ("icvl", "ICIP17_ICVL_REN_4x6x6.txt", "7.63"),
    ("icvl", "IJCAI16_ICVL_DeepModel.txt", "11.56"),
    ("icvl", "CVPR14_LRF_Results.txt", "12.58"),
]

ITOP_SIDE_ROW = {"head": "98.54", "neck": "99.20", "shoulders": "96.23", "elbows": "78.92", "hands": "68.35",
                 "torso": "98.52", "hips": "90.85", "knees": "90.75", "feet": "86.91"}


def _decimals(text: str) -> int:
    return len(text.split(".")[1])


@pytest.mark.parametrize(("dataset", "file", "published"), PUBLISHED_MM, ids=[p[1] for p in PUBLISHED_MM])
def test_published_mean_errors(reference_dir, dataset, file, published):
    r = evaluate_files(dataset, reference_dir / dataset / "predictions" / file,
                       reference_dir / dataset / "groundtruth_uvd.txt")
    assert f"{r['mean_error_mm']:.{_decimals(published)}f}" == published


@pytest.mark.parametrize(("dataset", "published"), [("nyu", "8.61"), ("icvl", "6.461")])
def test_a2j_against_the_authors_mat_ground_truth_prints_the_paper_number(reference_dir, capsys, dataset, published):
    pred = reference_dir / dataset / "predictions" / f"ICCV19_{dataset.upper()}_A2J.txt"
    gt = reference_dir / dataset / f"{dataset}_keypointsUVD_test.mat"
    assert main(["evaluate", "--dataset", dataset, str(pred), str(gt)]) == 0
    out = capsys.readouterr().out
    printed = re.search(r"mean error\s+([0-9.]+) mm", out).group(1)
    assert printed.startswith(published) and f"{float(printed):.{_decimals(published)}f}" == published


def test_itop_side_map_and_per_joint_row(reference_dir, capsys):
    pred = reference_dir / "itop_side" / "predictions_A2J_resultUVD.mat"
    gt = reference_dir / "itop_side" / "itop_side_keypoints3D_test.mat"
    r = evaluate_files("itop-side", pred, gt)
    assert r["num_frames"] == 4863  # the valid test frames only
    assert f"{100 * r['map']:.1f}" == "88.0"
    assert {k: f"{100 * v:.2f}" for k, v in r["per_group_map"].items()} == ITOP_SIDE_ROW
    assert main(["evaluate", "--dataset", "itop_side", str(pred), str(gt)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"mAP \(10 cm rule\)\s+88\.0\d %", out)
    for name, value in ITOP_SIDE_ROW.items():
        assert re.search(rf"^\s+{name}\s+{value}$", out, re.MULTILINE), name
