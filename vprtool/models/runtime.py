"""Compiled inference runtimes for the torch backbones: ONNX Runtime and OpenVINO.

``model.runtime`` picks how a backbone's forward pass runs:

- ``torch``: the eager torch module (BatchNorm folded, channels-last; see ``embed.py``);
- ``onnx``: the same module exported once to ONNX and run by ONNX Runtime (``onnxruntime``,
  a normal dependency); on 2 CPU cores about 2.5x the eager forward (``benchmarks/bench_embed.py``);
- ``openvino``: the same ONNX file compiled by OpenVINO (optional extra ``vprtool[openvino]``);
  forced to float32 inference, since its default on CPUs with AMX/AVX-512-BF16 is bfloat16,
  which moves descriptors by more than the 1e-4 cosine we allow.

The export is made from the very module the torch runtime runs (same checked weights) and
takes the raw ``uint8`` batch ``(B, H, W, 3)``: the cast, the NHWC → NCHW transpose and the
ImageNet normalisation are part of the graph, so the compiled runtime does every step after
the resize. The ONNX file is cached by backbone name, weights SHA-256, input size,
normalisation and torch version (:func:`export_onnx`) under :func:`cache_dir`
(``$VPRTOOL_CACHE_DIR``, else ``$XDG_CACHE_HOME/vprtool``, else ``~/.cache/vprtool``), in
``onnx/``; the first use of a backbone exports it (a few seconds), later ones only load it.

Threads: the compiled runtimes use ``torch.get_num_threads()`` intra-op threads (which honours
``OMP_NUM_THREADS`` / ``torch.set_num_threads``) and one inter-op thread, so a run with
``model.runtime=torch`` and one with ``onnx`` use the same cores.
"""

from __future__ import annotations

import abc
import copy
import hashlib
import importlib
import json
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from vprtool.errors import ModelError
from vprtool.io.files import temp_name
from vprtool.models.embed import BackboneIdentity, Preprocessing, TorchBackbone, resize_batch

RUNTIMES: tuple[str, ...] = ("torch", "onnx", "openvino")
CACHE_ENV = "VPRTOOL_CACHE_DIR"
# Bump when the exported graph changes (inputs, preprocessing, opset): old files are ignored.
EXPORT_VERSION = 1
OPSET = 17


def cache_dir() -> Path:
    """Root of vprtool's caches: ``$VPRTOOL_CACHE_DIR``, ``$XDG_CACHE_HOME/vprtool`` or ``~/.cache/vprtool``."""
    env = os.environ.get(CACHE_ENV, "").strip()
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "vprtool"


def runtime_threads() -> int:
    """Intra-op threads for the compiled runtimes: torch's own setting (same cores as eager)."""
    return max(1, int(torch.get_num_threads()))


class _Uint8Graph(nn.Module):
    """``(B, H, W, 3)`` uint8 → descriptors: cast, NHWC → NCHW, ``x * scale + shift``, network."""

    def __init__(self, net: nn.Module, scale: torch.Tensor, shift: torch.Tensor) -> None:
        super().__init__()
        self.net = net
        self.scale: torch.Tensor
        self.shift: torch.Tensor
        self.register_buffer("scale", scale.detach().clone().cpu().contiguous())
        self.register_buffer("shift", shift.detach().clone().cpu().contiguous())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = x.permute(0, 3, 1, 2).to(torch.float32)
        out: torch.Tensor = self.net(y * self.scale + self.shift)
        return out


def export_key(bb: TorchBackbone) -> str:
    """What identifies an exported graph: backbone, weights hash, input size, normalisation, torch."""
    pre = bb.preprocessing
    ident = {
        "backbone": bb.name,
        "weights_sha256": bb.weights_sha256,
        "input_size": list(pre.input_size),
        "mean": list(pre.mean),
        "std": list(pre.std),
        "pooling": pre.pooling,  # GAP / GeM p: part of the graph
        "torch": torch.__version__,
        "export_version": EXPORT_VERSION,
        "opset": OPSET,
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]


def export_onnx(bb: TorchBackbone, root: Path | None = None) -> Path:
    """The ONNX file of ``bb``'s forward pass (uint8 NHWC input), exported on first use.

    Cached as ``<root>/onnx/<name>-<h>x<w>-<key>.onnx`` with ``key`` from :func:`export_key`;
    written to a temporary file and renamed, so concurrent processes never read half a file.
    Raises ModelError when the export fails (missing ``onnx`` package, unwritable cache).
    """
    h, w = bb.input_size
    folder = (root if root is not None else cache_dir()) / "onnx"
    path = folder / f"{bb.name}-{h}x{w}-{export_key(bb)}.onnx"
    if path.is_file():
        return path
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ModelError(
            f"cannot create the model cache {folder} ({e.strerror}); set {CACHE_ENV} to a writable folder "
            "or use --set model.runtime=torch"
        ) from None
    # Export a CPU, contiguous-format copy (``Module.to`` works in place: the backbone's own
    # module stays as it is); the graph is the same, the traced weights plain.
    net = _Uint8Graph(copy.deepcopy(bb.net), bb._scale.view(1, 3, 1, 1), bb._shift.view(1, 3, 1, 1))
    net = net.to("cpu").to(memory_format=torch.contiguous_format).eval()  # type: ignore[call-overload]
    example = torch.zeros((2, h, w, 3), dtype=torch.uint8)
    # Named before anything is written (the exporter creates it), so the ``finally`` below
    # finds it whenever the export stops.
    tmp = str(temp_name(folder, path.stem + ".", ".tmp"))
    try:
        with warnings.catch_warnings(), torch.inference_mode(False), torch.no_grad():
            warnings.simplefilter("ignore")
            # The TorchScript exporter (dynamo=False): the dynamo one needs onnxscript and
            # cannot yet give this graph a dynamic batch axis (torch 2.13).
            torch.onnx.export(
                net,
                (example,),
                tmp,
                input_names=["images"],
                output_names=["descriptors"],
                dynamic_axes={"images": {0: "batch"}, "descriptors": {0: "batch"}},
                opset_version=OPSET,
                dynamo=False,
            )
        os.replace(tmp, path)
    except Exception as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ModelError(
            f"exporting {bb.name} to ONNX failed ({first}); pip install onnx, or use --set model.runtime=torch"
        ) from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


class CompiledBackbone(BackboneIdentity, abc.ABC):
    """A backbone whose forward pass runs in a compiled runtime (protocol of ``base.Backbone``).

    Keeps the torch backbone's identity (name, dim, preprocessing, weights hash/source), so a
    database built with one runtime is searched with another.
    """

    def __init__(self, bb: TorchBackbone) -> None:
        self.name = bb.name
        self.dim = int(bb.dim)
        self.preprocessing: Preprocessing = bb.preprocessing
        self.weights_sha256 = bb.weights_sha256
        self.weights_source = bb.weights_source
        self.threads = runtime_threads()

    @abc.abstractmethod
    def forward_uint8(self, batch: NDArray[np.uint8]) -> NDArray[np.float32]:
        """Descriptors ``(B, dim)`` of a resized uint8 batch ``(B, H, W, 3)`` (each runtime's own)."""

    def embed(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """Descriptors ``(B, dim)`` float32 of RGB uint8 images ``(H, W, 3)`` (any size)."""
        if len(images) == 0:
            return np.zeros((0, self.dim), dtype=np.float32)
        return self.forward_uint8(resize_batch(images, self.input_size))


def _import_runtime(module: str, missing: str) -> Any:
    """The Python module of an optional runtime; ModelError ``missing`` (how to install it, or
    what to use instead) when it is not installed."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ModelError(missing) from None


class OnnxBackbone(CompiledBackbone):
    """``model.runtime=onnx``: the exported graph run by ONNX Runtime on the CPU."""

    runtime = "onnx"

    def __init__(self, bb: TorchBackbone, root: Path | None = None) -> None:
        ort = _import_runtime(
            "onnxruntime",
            "model.runtime=onnx needs onnxruntime: pip install onnxruntime, or use --set model.runtime=torch",
        )
        super().__init__(bb)
        self.model_path = export_onnx(bb, root)
        so = ort.SessionOptions()
        so.intra_op_num_threads = self.threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.log_severity_level = 3
        # No busy-waiting between kernels: on cores shared with other work (2 cores, several
        # jobs) spinning threads cost more than they save (b1: 24 vs 38 ms/img, load 10).
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self._session = ort.InferenceSession(str(self.model_path), so, providers=["CPUExecutionProvider"])

    def forward_uint8(self, batch: NDArray[np.uint8]) -> NDArray[np.float32]:
        out = self._session.run(None, {"images": np.ascontiguousarray(batch, dtype=np.uint8)})[0]
        return np.ascontiguousarray(out, dtype=np.float32)


class OpenVinoBackbone(CompiledBackbone):
    """``model.runtime=openvino``: the exported graph compiled by OpenVINO for the CPU (float32)."""

    runtime = "openvino"

    def __init__(self, bb: TorchBackbone, root: Path | None = None) -> None:
        ov = _import_runtime(
            "openvino",
            "model.runtime=openvino needs OpenVINO: pip install 'vprtool[openvino]', or use "
            "--set model.runtime=onnx",
        )
        super().__init__(bb)
        self.model_path = export_onnx(bb, root)
        core = ov.Core()
        self._compiled = core.compile_model(
            core.read_model(str(self.model_path)),
            "CPU",
            {
                "INFERENCE_NUM_THREADS": self.threads,
                "PERFORMANCE_HINT": "LATENCY",
                # bf16 (its default on AMX CPUs) moves descriptors by ~3e-4 cosine: keep f32.
                "INFERENCE_PRECISION_HINT": "f32",
            },
        )
        self._request = self._compiled.create_infer_request()

    def forward_uint8(self, batch: NDArray[np.uint8]) -> NDArray[np.float32]:
        res = self._request.infer({0: np.ascontiguousarray(batch, dtype=np.uint8)})
        return np.array(res[self._compiled.output(0)], dtype=np.float32, copy=True)


def compile_backbone(bb: TorchBackbone, runtime: str, root: Path | None = None) -> Any:
    """``bb`` running on ``runtime`` (``torch`` returns it unchanged).

    A compiled runtime on a CUDA device is not offered by the CPU wheels: then the torch
    backbone is kept, with a warning. Raises ModelError for an unknown runtime.
    """
    rt = (runtime or "torch").lower()
    if rt not in RUNTIMES:
        raise ModelError(f"unknown model.runtime '{runtime}': use one of {', '.join(RUNTIMES)}")
    if rt == "torch":
        return bb
    if bb.device.type != "cpu":
        warnings.warn(
            f"model.runtime={rt} runs on the CPU only; device {bb.device} keeps the torch runtime",
            stacklevel=2,
        )
        return bb
    compiled: CompiledBackbone = OnnxBackbone(bb, root) if rt == "onnx" else OpenVinoBackbone(bb, root)
    return compiled
