"""What a model file is, found by parsing it as what it claims to be (never by one byte or the suffix).

:func:`open_model_file` parses a file once and hands the parsed part on in a :class:`ModelFile`
(the ONNX graph, the safetensors header), so that a reader does not parse it again.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree.ElementTree import ParseError, XMLPullParser

from a2j.fileio import model_path
from a2j.models.weights import A2J_ResNet50_Weights, resolve_a2j_weights

__all__ = ["EXPORTED_KINDS", "ModelFile", "open_model_file", "file_kind"]

EXPORTED_KINDS = {"onnx": "ONNX", "torchscript": "TorchScript", "openvino": "OpenVINO"}


@dataclass(frozen=True)
class ModelFile:
    """A model file and its kind; ``parsed``: the ONNX ``ModelProto`` (without external data) for "onnx",
    the header dict for "safetensors", else None."""

    path: Path
    kind: str
    parsed: Any = None


def file_kind(path: str | Path | ModelFile) -> str:
    """The kind of a model file: "safetensors", "torch", "torchscript", "onnx", "openvino" (IR .xml)
    or "unknown"."""
    return open_model_file(path).kind


# torch.save's legacy (pre-1.6) format begins with a pickled magic number (torch.serialization).
_TORCH_LEGACY_MAGIC = (0x1950A86A20F9469CFC6C).to_bytes(10, "little")
_MAX_SAFETENSORS_HEADER = 100_000_000  # the safetensors library's own limit


def authors_file(name: str | Path) -> Path | None:
    """Where the authors' file of a weights enum name (``A2J_ResNet50_Weights.NYU``) lies (the torch hub
    cache, as ``a2j weights`` lists), or None for any other name."""
    text = str(name)
    if not text.startswith(f"{A2J_ResNet50_Weights.__name__}.") or Path(text).exists():
        return None
    return resolve_a2j_weights("resnet50", text).path()


def authors_dataset(path: str | Path) -> str | None:
    """The dataset of an authors' released file by its published name (NYU.pth, ITOP_side.pth, ...) or
    weights enum name, else None: those files record no dataset of their own."""
    text = Path(path).name
    for weights in A2J_ResNet50_Weights:
        if text in (weights.meta["file_name"], f"{A2J_ResNet50_Weights.__name__}.{weights.name}"):
            return weights.meta["dataset"]
    return None


def open_model_file(path: str | Path | ModelFile) -> ModelFile:
    """``path`` parsed once as what it claims to be (FileNotFoundError when it is not a file); a
    ``ModelFile`` comes back as it is, so every reader takes either.

    safetensors: u64 header length + a JSON object of that length; zip: a readable archive
    (TorchScript when it holds compiled code, else ``torch.save``); legacy torch: a pickle whose
    first object is torch's magic number; OpenVINO: XML whose root is ``<net>``; ONNX: a protobuf
    ``ModelProto`` with a graph.
    """
    if isinstance(path, ModelFile):
        return path
    path = model_path(authors_file(path) or path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(32)
        if len(head) >= 8:
            n = int.from_bytes(head[:8], "little")
            if 2 <= n <= min(size - 8, _MAX_SAFETENSORS_HEADER) and head[8:9] == b"{":
                f.seek(8)
                try:
                    header = json.loads(f.read(n))
                except (UnicodeDecodeError, json.JSONDecodeError):
                    header = None
                if isinstance(header, dict):
                    return ModelFile(path, "safetensors", header)
    if _is_legacy_torch(head):
        return ModelFile(path, "torch")
    if zipfile.is_zipfile(path):
        return ModelFile(path, _zip_kind(path))
    if head.lstrip()[:1] == b"<" and _is_openvino_ir(path):
        return ModelFile(path, "openvino")
    proto = _onnx_proto(path)
    if proto is not None:
        return ModelFile(path, "onnx", proto)
    return ModelFile(path, "unknown")


def _zip_kind(path: Path) -> str:
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
    except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError):
        # NotImplementedError: a corrupt header claims a zip version or method zipfile lacks
        return "unknown"
    if any("/code/" in n or n.endswith("/constants.pkl") for n in names):
        return "torchscript"
    if any(n.endswith("data.pkl") for n in names):
        return "torch"
    return "unknown"


def _is_openvino_ir(path: Path) -> bool:
    # An OpenVINO IR model (.xml) is XML whose root element is <net ...>; its first 4 KiB tell.
    with open(path, "rb") as f:
        text = f.read(4096).lstrip()
    parser = XMLPullParser(events=("start",))
    try:
        parser.feed(text)
        return any(element.tag == "net" for _, element in parser.read_events())
    except ParseError:
        return False


def _is_legacy_torch(head: bytes) -> bool:
    # PROTO n (2..5), an optional FRAME (protocol 4+), then LONG1 of 10 bytes = the magic number.
    if len(head) < 2 or head[0] != 0x80 or not 2 <= head[1] <= 5:
        return False
    rest = head[2:]
    if rest[:1] == b"\x95":
        rest = rest[9:]
    return rest[:2] == b"\x8a\x0a" and rest[2:12] == _TORCH_LEGACY_MAGIC


def _onnx_proto(path: Path) -> Any:
    """The file's ``onnx.ModelProto`` (without external data), or None when it is not an ONNX model."""
    try:  # the optional extra a2j[onnx]; without it no file is ONNX
        import onnx
        from google.protobuf.message import DecodeError
    except ImportError:
        return None
    try:
        proto = onnx.load(str(path), load_external_data=False)
    except (DecodeError, ValueError, OSError, RuntimeError, UnicodeDecodeError):
        return None
    # Protobuf parses many byte strings; a real model names its IR version and has a graph.
    return proto if proto.ir_version > 0 and len(proto.graph.node) > 0 else None
