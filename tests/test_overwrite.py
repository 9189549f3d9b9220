"""``--overwrite`` everywhere an output could replace an earlier one: without it, each command refuses
the earlier file (exit 2, one line naming the flag and the file) and leaves it as it was."""

from __future__ import annotations

import pytest

from a2j.cli import main

# command line with OUT where the earlier file is; the refusal comes before any model or data is read
CASES = {
    "export": ["export", "m.safetensors", "--format", "onnx", "--out", "OUT.onnx"],
    "convert-official": ["convert-official", "NYU.pth", "--out", "OUT.safetensors"],
    "test --json": ["test", "--dataset", "nyu", "--data-root", "ROOT", "--checkpoint", "m.safetensors",
                    "--out", "new.txt", "--json", "OUT.json"],
    "evaluate --json": ["evaluate", "--dataset", "nyu", "p.txt", "g.txt", "--json", "OUT.json"],
    "data stats --json": ["data", "stats", "--dataset", "nyu", "--data-root", "ROOT", "--json", "OUT.json"],
    "weights --json": ["weights", "--json", "OUT.json"],
    "live --jsonl": ["live", "m.safetensors", "--source", "folder", "ROOT", "--jsonl", "OUT.jsonl"],
    "benchmark live --json": ["benchmark", "live", "--checkpoint", "m.safetensors", "--dataset", "nyu",
                              "--data-root", "ROOT", "--json", "OUT.json"],
    "benchmark model --json": ["benchmark", "model", "--backbones", "resnet18", "--sizes", "64", "--batches", "1",
                               "--json", "OUT.json"],
}


@pytest.mark.parametrize("case", list(CASES))
def test_an_earlier_output_is_refused_without_overwrite(case, tmp_path, capsys) -> None:
    root = tmp_path / "root"
    root.mkdir()
    argv = []
    out = None
    for word in CASES[case]:
        if word.startswith("OUT"):
            out = tmp_path / word.replace("OUT", "earlier")
            out.write_bytes(b"the user's file\n")
            word = str(out)
        elif word == "ROOT":
            word = str(root)
        argv.append(word)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds an earlier result" in err[0] and str(out) in err[0] and "--overwrite" in err[0]
    assert out.read_bytes() == b"the user's file\n"
