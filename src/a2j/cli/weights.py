"""`a2j weights`: the authors' released models (``a2j.models.A2J_ResNet50_Weights``) and where to put them.

    a2j weights            # table: name, dataset, joints, input, published figure, file, found?
    a2j weights --json out.json
"""

from __future__ import annotations

import argparse

HELP = "list the authors' released A2J weights (torchvision-style enums) and where a2j looks for each file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", metavar="FILE", help="also write the list as JSON to FILE")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --json file")


def _figure(published: dict) -> str:
    if "mean_error_mm" in published:
        return f"{published['mean_error_mm']:g} mm"
    if "map" in published:
        return f"mAP {published['map']:g}"
    return f"PDJ {published['pdj_average']:g}"


def run(args: argparse.Namespace) -> int:
    from a2j.cli import common
    from a2j.fileio import write_json_atomic
    from a2j.models.weights import PUBLISHED_AT, A2J_ResNet50_Weights

    if args.json:
        common.check_out_file(args.json, "--json", overwrite=args.overwrite)
    rows = []
    for w in A2J_ResNet50_Weights:
        m = w.meta
        rows.append({"name": f"A2J_ResNet50_Weights.{w.name}", "dataset": m["dataset"], "joints": m["num_joints"],
                     "depth": m["depth"], "input_size": m["input_size"], "mean": m["mean"], "std": m["std"],
                     "preprocessing": m["preprocessing"], "published": m["published"], "file": m["file_name"],
                     "path": str(w.path()), "found": w.path().is_file(), "url": w.url})
    width = max(len(r["name"]) for r in rows)
    print(f"{'weights':<{width}}  {'dataset':<10} {'K':>3} {'input':>5}  {'published':<11} {'file':<14} found")
    for r in rows:
        print(f"{r['name']:<{width}}  {r['dataset']:<10} {r['joints']:>3} {r['input_size']:>5}  "
              f"{_figure(r['published']):<11} {r['file']:<14} {'yes' if r['found'] else 'no'}")
    folder = A2J_ResNet50_Weights.NYU.path().parent
    print(f"\nfiles are read from {folder}/ (follows $TORCH_HOME); a2j does not download them.")
    print(f"The authors publish all six in one folder: {PUBLISHED_AT['google_drive']} (Google Drive), "
          f"{PUBLISHED_AT['baidu_yun']} (Baidu Yun).")
    print("use: a2j_resnet50(weights=A2J_ResNet50_Weights.NYU), or a2j predict <folder>/NYU.pth ... --dataset nyu")
    if args.json:
        write_json_atomic(args.json, rows)
    return 0
