"""Per-dataset protocols on synthetic data with hand-computed answers, and bad-input errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io as sio

from a2j.camera import uvd_to_xyz, xyz_to_uvd
from a2j.data.specs import get_spec
from a2j.evaluation import evaluate, evaluate_files, load_uvd
from a2j.evaluation.predictions import write_hands2017, write_result_uvd_mat, write_uvd_txt


def _hand_gt(name: str, n: int = 50, seed: int = 0) -> np.ndarray:
    """(n, K, 3) u, v px, d mm: a hand 500-800 mm from the camera, inside the image."""
    spec = get_spec(name)
    rng = np.random.default_rng(seed)
    w, h = spec.image_size
    u = rng.uniform(0.3 * w, 0.7 * w, (n, spec.num_joints))
    v = rng.uniform(0.3 * h, 0.7 * h, (n, spec.num_joints))
    d = rng.uniform(500, 800, (n, spec.num_joints))
    return np.stack([u, v, d], axis=-1)


def _shifted(name: str, gt_uvd: np.ndarray, offset_xyz) -> np.ndarray:
    """Move every joint by a fixed 3D offset (in the dataset's depth unit) and project back."""
    intr = get_spec(name).intrinsics
    return xyz_to_uvd(uvd_to_xyz(gt_uvd, intr) + np.asarray(offset_xyz), intr)


@pytest.mark.parametrize("name", ["nyu", "icvl", "hands2017", "msra"])
def test_hand_protocol_recovers_a_known_3d_offset(name):
    gt = _hand_gt(name)
    pred = _shifted(name, gt, (3.0, -4.0, 12.0))  # |offset| = 13 mm exactly
    r = evaluate(name, pred, gt)
    assert r["mean_error_mm"] == pytest.approx(13.0, abs=1e-9)
    assert set(r["per_joint_error_mm"]) == set(get_spec(name).joint_names)
    assert r["success_rate"]["12"] == 0.0 and r["success_rate"]["14"] == 1.0  # 13 +- rounding: not tested
    assert list(r["success_rate"])[:3] == ["0", "1", "2"] and len(r["success_rate"]) == 81
    assert "map" not in r and "pdj" not in r


def test_error_is_measured_in_3d_not_in_pixels():
    # Two frames, same pixel error, one twice as far away: the 3D error doubles with depth.
    spec = get_spec("nyu")
    gt = np.tile([[320.0, 240.0, 500.0]], (2, spec.num_joints, 1))
    gt[1, :, 2] = 1000.0
    pred = gt.copy()
    pred[..., 0] += 10.0  # 10 px along u
    r = evaluate("nyu", pred, gt)
    fx = spec.intrinsics.fx
    assert r["mean_error_mm"] == pytest.approx((10 * 500 / fx + 10 * 1000 / fx) / 2)


def test_itop_protocol_metres_to_mm_and_ten_cm_rule():
    spec = get_spec("itop-side")
    rng = np.random.default_rng(3)
    gt_xyz = rng.normal(0, 0.4, (40, 15, 3))
    gt_xyz[..., 2] = rng.uniform(2.5, 3.5, (40, 15))
    offsets = np.zeros((40, 15, 3))
    offsets[:, :, 0] = 0.05  # 5 cm: detected
    offsets[:10, 6, 0] = 0.15  # R hand missed in 10 of 40 frames
    offsets[:20, 7, 1] = 0.12  # L hand missed in 20 of 40 frames
    gt = xyz_to_uvd(gt_xyz, spec.intrinsics)
    pred = xyz_to_uvd(gt_xyz + offsets, spec.intrinsics)
    r = evaluate("itop-side", pred, gt)
    assert r["per_joint_map"]["R hand"] == pytest.approx(0.75)
    assert r["per_joint_map"]["L hand"] == pytest.approx(0.5)
    assert r["per_group_map"]["hands"] == pytest.approx(0.625)
    assert r["per_group_map"]["head"] == 1.0 and list(r["per_group_map"])[2] == "shoulders"
    assert r["map"] == pytest.approx((13 + 0.75 + 0.5) / 15)
    assert r["per_joint_error_mm"]["head"] == pytest.approx(50.0)  # metres reported in mm


def test_k2hpd_pdj_with_uint8_ground_truth(tmp_path):
    n = 20
    gt = np.full((n, 19, 2), 100, dtype=np.uint8)
    gt[:, 1] = (100, 60)
    gt[:, 9] = (90, 100)
    gt[:, 12] = (110, 100)  # torso: (100, 60) to (100, 100) = 40 px
    pred = gt.astype(float)
    pred[:, :, 0] -= 3.0  # 3 px left of uint8 values (a wrap-around would give ~253 px)
    sio.savemat(tmp_path / "gt.mat", {"keypointsTest": gt})
    write_uvd_txt(tmp_path / "pred.txt", pred)
    r = evaluate_files("k2hpd", tmp_path / "pred.txt", tmp_path / "gt.mat")
    assert r["mean_error_px"] == pytest.approx(3.0)
    assert r["pdj"] == {"0.05": 0.0, "0.10": 1.0, "0.15": 1.0, "0.20": 1.0}  # 3 px > 2 px, < 4 px
    assert r["pdj_average"] == pytest.approx(0.75)
    assert "mean_error_mm" not in r


def test_hands2017_lines_projected_with_its_intrinsics(tmp_path):
    gt = _hand_gt("hands2017", n=5)
    intr = get_spec("hands2017").intrinsics
    write_hands2017(tmp_path / "gt.txt", uvd_to_xyz(gt, intr))
    write_hands2017(tmp_path / "pred.txt", uvd_to_xyz(gt, intr) + [0.0, 6.0, 8.0])
    r = evaluate_files("hands2017", tmp_path / "pred.txt", tmp_path / "gt.txt")
    assert r["mean_error_mm"] == pytest.approx(10.0, abs=1e-3)


# --------------------------------------------------------------------------- bad input
def test_unknown_dataset():
    with pytest.raises(ValueError, match="unknown dataset 'nyu2'"):
        evaluate("nyu2", np.zeros((1, 14, 3)), np.zeros((1, 14, 3)))


def test_frame_count_mismatch_names_both_files_and_the_line(tmp_path):
    gt = _hand_gt("icvl", n=10)
    write_uvd_txt(tmp_path / "gt.txt", gt)
    write_uvd_txt(tmp_path / "pred.txt", gt[:9])
    with pytest.raises(ValueError, match=r"pred.txt has 9 frames but .*gt.txt has 10; .*gt.txt: line 10"):
        evaluate_files("icvl", tmp_path / "pred.txt", tmp_path / "gt.txt")


def test_joint_count_mismatch(tmp_path):
    write_uvd_txt(tmp_path / "gt.txt", _hand_gt("icvl"))  # 16 joints given to NYU (14)
    with pytest.raises(ValueError, match=r"gt.txt: line 1 has 48 numbers; expected 14 joints x 3 = 42"):
        evaluate_files("nyu", tmp_path / "gt.txt", tmp_path / "gt.txt")
    with pytest.raises(ValueError, match=r"shape \(50, 16, 3\) does not fit nyu"):
        evaluate("nyu", _hand_gt("icvl"), _hand_gt("icvl"))


def test_metres_where_millimetres_expected(tmp_path):
    gt = _hand_gt("nyu")
    metres = gt.copy()
    metres[..., 2] /= 1000.0
    write_uvd_txt(tmp_path / "gt.txt", gt)
    write_uvd_txt(tmp_path / "pred_m.txt", metres)
    with pytest.raises(ValueError, match=r"pred_m.txt: line 1: depth values look like metres.*expects millimetres"):
        evaluate_files("nyu", tmp_path / "pred_m.txt", tmp_path / "gt.txt")
    with pytest.raises(ValueError, match=r"predictions frame 0 \(0-based\): depth values look like metres"):
        evaluate("nyu", metres, gt)
    # an untrained model's validation may opt out; the error is then simply large
    assert evaluate("nyu", metres, gt, check_units=False)["mean_error_mm"] > 400


def test_millimetres_where_metres_expected(tmp_path):
    spec = get_spec("itop-side")
    rng = np.random.default_rng(0)
    uvd_m = np.stack([rng.uniform(100, 200, (8, 15)), rng.uniform(60, 200, (8, 15)),
                      rng.uniform(2.5, 3.5, (8, 15))], axis=-1)
    uvd_mm = uvd_m * [1, 1, 1000]
    write_result_uvd_mat(tmp_path / "pred_mm.mat", uvd_mm)
    sio.savemat(tmp_path / "gt.mat", {"keypoints3D": uvd_to_xyz(uvd_m, spec.intrinsics)})  # ITOP: x, y, z metres
    assert evaluate_files("itop-side", tmp_path / "gt.mat", tmp_path / "gt.mat")["map"] == 1.0
    with pytest.raises(ValueError, match=r"pred_mm.mat: frame 0 \(0-based\): depth values look like millimetres"):
        evaluate_files("itop-side", tmp_path / "pred_mm.mat", tmp_path / "gt.mat")


def test_camera_coordinates_given_as_uvd(tmp_path):
    gt = _hand_gt("icvl")
    xyz = uvd_to_xyz(gt, get_spec("icvl").intrinsics)
    write_uvd_txt(tmp_path / "gt.txt", gt)
    write_uvd_txt(tmp_path / "xyz.txt", xyz)
    with pytest.raises(ValueError, match=r"xyz.txt: line \d+: u, v do not look like pixel coordinates"):
        evaluate_files("icvl", tmp_path / "xyz.txt", tmp_path / "gt.txt")
    # Declared as camera coordinates, the same file is projected and scores zero error.
    r = evaluate_files("icvl", tmp_path / "xyz.txt", tmp_path / "gt.txt", pred_coords="xyz")
    assert r["mean_error_mm"] == pytest.approx(0.0, abs=1e-3)


def test_nan_in_arrays_is_refused():
    gt = _hand_gt("nyu", n=3)
    pred = gt.copy()
    pred[2, 5, 1] = np.nan
    with pytest.raises(ValueError, match=r"predictions: frame 2 \(0-based\), joint 5 \(middle mid\), coordinate 1"):
        evaluate("nyu", pred, gt)


def test_a2j_file_for_another_dataset_is_refused(tmp_path):
    from a2j.evaluation.predictions import write_a2j_predictions

    gt = _hand_gt("icvl", n=4)
    write_a2j_predictions(tmp_path / "p.npz", gt, dataset="icvl")
    write_uvd_txt(tmp_path / "gt.txt", gt)
    # the text file holds 6 decimals, the .npz full float64
    r = evaluate_files("icvl", tmp_path / "p.npz", tmp_path / "gt.txt")
    assert r["mean_error_mm"] == pytest.approx(0, abs=1e-5)
    with pytest.raises(ValueError, match="p.npz: metadata field 'dataset' is 'icvl', not 'msra'"):
        evaluate_files("msra", tmp_path / "p.npz", tmp_path / "p.npz")


# --------------------------------------------------------------------------- frame selection
def test_nyu_joint_data_mat_and_36_joint_predictions_use_the_14_protocol_joints(tmp_path):
    spec = get_spec("nyu")
    rng = np.random.default_rng(5)
    n = 12
    full = np.stack([rng.uniform(200, 440, (3, n, 36)), rng.uniform(150, 330, (3, n, 36)),
                     rng.uniform(600, 900, (3, n, 36))], axis=-1)  # joint_data.mat: (Kinect, N, 36, 3)
    sio.savemat(tmp_path / "joint_data.mat", {"joint_uvd": full, "joint_xyz": full * 0})
    pred36 = full[0].copy()
    others = [j for j in range(36) if j not in spec.joint_subset]
    pred36[:, others, 2] += 300.0  # errors on joints outside the protocol must not count
    pred36[:, 0, 2] += 10.0  # 10 mm depth error on protocol joint 0 ("pinky tip")
    write_uvd_txt(tmp_path / "pred36.txt", pred36)
    r = evaluate_files("nyu", tmp_path / "pred36.txt", tmp_path / "joint_data.mat")
    # a 10 mm depth change along the pixel's ray moves the point 10 * |((u-cx)/fx, (v-cy)/fy, 1)| mm
    i = spec.intrinsics
    u, v = full[0, :, 0, 0], full[0, :, 0, 1]
    expected = np.mean(10.0 * np.sqrt(((u - i.cx) / i.fx) ** 2 + ((v - i.cy) / i.fy) ** 2 + 1))
    assert r["per_joint_error_mm"]["pinky tip"] == pytest.approx(expected, abs=1e-4)
    assert r["mean_error_mm"] == pytest.approx(expected / 14, abs=1e-4)


def test_itop_predictions_for_all_frames_are_reduced_to_valid_frames(tmp_path):
    import h5py

    spec = get_spec("itop-side")
    rng = np.random.default_rng(2)
    n = 8
    valid = np.array([1, 1, 0, 1, 0, 1, 1, 1], dtype=np.uint8)
    xyz = rng.normal(0, 0.3, (n, 15, 3))
    xyz[..., 2] = rng.uniform(2.5, 3.5, (n, 15))
    with h5py.File(tmp_path / "ITOP_side_test_labels.h5", "w") as h5:
        h5["id"] = np.array([f"{i:02d}".encode() for i in range(n)])
        h5["is_valid"] = valid
        h5["real_world_coordinates"] = xyz.astype(np.float32)
    pred = xyz_to_uvd(xyz, spec.intrinsics)
    pred[valid == 0, :, 2] += 1.0  # 1 m off on the invalid frames: ignored by the protocol
    write_result_uvd_mat(tmp_path / "all.mat", pred)
    r = evaluate_files("itop-side", tmp_path / "all.mat", tmp_path / "ITOP_side_test_labels.h5")
    assert r["num_frames"] == 6 and r["map"] == 1.0
    write_result_uvd_mat(tmp_path / "seven.mat", pred[:7])
    with pytest.raises(ValueError, match="seven.mat has 7 frames but .*labels.h5 has 6"):
        evaluate_files("itop-side", tmp_path / "seven.mat", tmp_path / "ITOP_side_test_labels.h5")


def test_named_frames_are_matched_by_name(tmp_path):
    intr = get_spec("hands2017").intrinsics
    xyz = uvd_to_xyz(_hand_gt("hands2017", n=4), intr)
    names = [f"image_D{i:08d}.png" for i in range(1, 5)]
    write_hands2017(tmp_path / "gt.txt", xyz, frames=names)  # annotation-style names
    order = [2, 0, 3, 1]
    write_hands2017(tmp_path / "pred.txt", xyz[order] + [0, 0, 4.0], frames=[f"frame/images/{names[i]}" for i in order])
    assert evaluate_files("hands2017", tmp_path / "pred.txt", tmp_path / "gt.txt")["mean_error_mm"] == pytest.approx(
        4.0, abs=1e-3)
    write_hands2017(tmp_path / "part.txt", xyz[:3], frames=names[:3])
    with pytest.raises(ValueError, match=r"part.txt: no prediction for 1 ground-truth frame\(s\), first 'image_D0+4"):
        evaluate_files("hands2017", tmp_path / "part.txt", tmp_path / "gt.txt")


# --------------------------------------------------------------------------- pixel <-> camera
# Each dataset's projection, typed from A2J.md §5 (not read from a2j's specs): u, v, Z -> X, Y.
_PROJECTIONS = {
    "nyu": lambda u, v, z: ((u - 320) * z / 588.03, (v - 240) * z / -587.07),
    "icvl": lambda u, v, z: ((u - 160) * z / 240.99, (v - 120) * z / 240.96),
    "hands2017": lambda u, v, z: ((u - 315.944855) * z / 475.065948, (v - 245.287079) * z / 475.065857),
    "itop-side": lambda u, v, z: ((u - 160) * z * 0.0035, (120 - v) * z * 0.0035),
    "itop-top": lambda u, v, z: ((u - 160) * z * 0.0035, (120 - v) * z * 0.0035),
}


@pytest.mark.parametrize("name", list(_PROJECTIONS))
def test_camera_coordinates_are_projected_with_the_datasets_intrinsics(name, tmp_path):
    spec = get_spec(name)
    rng = np.random.default_rng(7)
    w, h = spec.image_size
    u = rng.uniform(0.3 * w, 0.7 * w, (6, spec.num_joints))
    v = rng.uniform(0.3 * h, 0.7 * h, (6, spec.num_joints))
    z = rng.uniform(2.5, 3.5, u.shape) if spec.depth_unit == "m" else rng.uniform(500, 800, u.shape)
    x, y = _PROJECTIONS[name](u, v, z)
    np.savetxt(tmp_path / "xyz.txt", np.stack([x, y, z], -1).reshape(6, -1), fmt="%.12g")
    kp = load_uvd(name, tmp_path / "xyz.txt", coords="xyz")
    np.testing.assert_allclose(kp.values, np.stack([u, v, z], -1), rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", list(_PROJECTIONS))
def test_pixel_error_becomes_mm_with_the_datasets_focal_lengths(name):
    # One frame per depth; every joint at the principal point, the prediction 10 px off in u (then v).
    spec = get_spec(name)
    depths = [2.5, 3.0] if spec.depth_unit == "m" else [500.0, 800.0]
    cx, cy = (spec.intrinsics.cx, spec.intrinsics.cy)
    gt = np.array([[[cx, cy, z]] * spec.num_joints for z in depths])
    for axis in (0, 1):
        pred = gt.copy()
        pred[..., axis] += 10.0
        # the 3D error of a 10 px step at depth z, from the typed projection (metres -> mm for ITOP)
        step = [abs(_PROJECTIONS[name](cx + 10 * (axis == 0), cy + 10 * (axis == 1), z)[axis]
                    - _PROJECTIONS[name](cx, cy, z)[axis]) for z in depths]
        mm = [s * (1000.0 if spec.depth_unit == "m" else 1.0) for s in step]
        r = evaluate(name, pred, gt)
        assert r["mean_error_mm"] == pytest.approx(np.mean(mm), rel=1e-12)
        if spec.map_threshold_mm is not None:
            # ITOP: 10 px is 35 mm per metre of depth: 87.5 mm (hit) at 2.5 m, 105 mm (miss) at 3 m
            assert mm == pytest.approx([87.5, 105.0]) and r["map"] == pytest.approx(0.5)
