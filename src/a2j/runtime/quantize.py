"""Int8 A2J through ONNX Runtime static quantisation (QDQ format), calibrated on crops.

Only the convolutions are quantised (per-channel int8 weights, uint8 activations: the pair
ONNX Runtime's x86 VNNI/AMX kernels run fastest); the decoding (softmax, weighted sums)
stays in float32 because its inputs are a few thousand values per joint and rounding the
anchor weights would move every joint.
"""

from __future__ import annotations

import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path

import numpy as np

from a2j.fileio import atomic_write

__all__ = ["quantize_onnx"]


class _Reader:
    """ONNX Runtime ``CalibrationDataReader``: one crop at a time."""

    def __init__(self, crops: np.ndarray, input_name: str):
        self._iter: Iterator[dict] = iter({input_name: crops[i : i + 1]} for i in range(len(crops)))

    def get_next(self) -> dict | None:
        return next(self._iter, None)


def quantize_onnx(fp32_path: str | Path, out: str | Path, calibration: np.ndarray, *,
                  per_channel: bool = True, float_nodes: Collection[str] = ()) -> Path:
    """Write a static-QDQ int8 copy of an exported A2J ``.onnx`` calibrated on ``calibration`` (N, 1, S, S);
    the nodes named in ``float_nodes`` stay in float (the mixed recipe of :mod:`a2j.runtime.mixed`)."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(_Reader, CalibrationDataReader):
        pass

    out = Path(out)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        # Shape inference + graph cleanup first, as ONNX Runtime's quantisation guide recommends.
        # (without ONNX Runtime's graph rewrite, which renames nodes: ``float_nodes`` name the export's)
        quant_pre_process(str(fp32_path), str(prepared), skip_symbolic_shape=True, skip_optimization=True)
        quantize_static(
            str(prepared), str(out), Reader(calibration.astype(np.float32), "crop"),
            quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            per_channel=per_channel, op_types_to_quantize=["Conv"], nodes_to_exclude=sorted(float_nodes),
            extra_options={"ActivationSymmetric": False, "WeightSymmetric": True},
        )
    _copy_metadata(Path(fp32_path), out)
    return out


def _copy_metadata(src: Path, dst: Path) -> None:
    """Carry the a2j metadata_props over (the quantiser writes a fresh model proto)."""
    import onnx

    source = onnx.load(str(src), load_external_data=False)
    target = onnx.load(str(dst))
    keys = {p.key for p in target.metadata_props}
    for prop in source.metadata_props:
        if prop.key not in keys:
            target.metadata_props.add(key=prop.key, value=prop.value)
    with atomic_write(dst) as f:
        f.write(target.SerializeToString())
