"""`a2j convert-official IN.pth --out OUT [--dataset NAME]`: an authors' released checkpoint → a2j's format."""

from __future__ import annotations

import argparse

HELP = "convert an authors' released A2J .pth checkpoint into a2j's .safetensors format"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN.pth", help="authors' checkpoint (NYU.pth, ICVL.pth, ..., K2HPD.pth)")
    from a2j.cli import common

    common.flag_or_positional(parser, "--out", metavar="FILE", help="a2j checkpoint to write (.safetensors)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --out file (only once the new one is complete)")
    parser.add_argument(
        "--dataset", default=None,
        help="dataset the file was trained on (nyu, icvl, hands2017, itop-side, itop-top, k2hpd); found from the "
             "file's published name (NYU.pth, ITOP_side.pth, ...) when left out",
    )


def run(args: argparse.Namespace) -> int:
    from a2j.checkpoint import load_checkpoint, open_model_file, preprocessing_of, save_checkpoint
    from a2j.cli import common

    common.check_out_file(args.out, overwrite=args.overwrite)
    source = open_model_file(args.input)
    if source.kind == "safetensors":  # also an earlier conversion: nothing to convert
        raise ValueError(f"{source.path}: already an a2j .safetensors checkpoint, not an authors' .pth file")
    model, meta = load_checkpoint(source, dataset=args.dataset)
    if preprocessing_of(meta) != "authors":
        raise ValueError(f"{source.path}: not an authors' checkpoint (it is an a2j training checkpoint)")
    out = save_checkpoint(args.out, model, meta)
    print(
        f"wrote {out}: {meta['architecture']} A2J, {meta['num_joints']} joints, "
        f"{'3D' if meta['depth'] else '2D'}, dataset {meta['dataset']}, input {meta['input_size']}, "
        f"preprocessing {meta['preprocessing']}"
    )
    return 0
