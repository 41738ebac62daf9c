"""Shared helpers of the model tests: oracle outputs of a synthetic sequence and a tiny ONNX model.

The tiny model is untrained (random weights, seed 0): it exercises export, shapes and windowing,
never accuracy. It is exported once per test session into a temporary folder.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import numpy as np

from watch_blender.core.model.output_layout import join_outputs
from watch_blender.core.window_spec import OUTPUTS


def oracle_outputs(seq: dict[str, np.ndarray]) -> np.ndarray:
    """The raw outputs a perfect network would give: the sequence's targets, (T, OUTPUT_SIZE)."""
    return join_outputs({k: np.asarray(seq[k], dtype=np.float64) for k in OUTPUTS}, np)


class OracleRunner:
    """Stands in for WatchRunner: returns fixed raw outputs whatever the conditions."""

    def __init__(self, outputs: np.ndarray) -> None:
        self.outputs = outputs

    def __call__(self, conditions, valid, progress=None, cancel=None):  # noqa: ANN001
        return self.outputs


def tiny_net(seed: int = 0, d_model: int = 32, layers: int = 2, motion_features: bool = False):  # noqa: ANN201
    import torch

    from training.network import NetConfig, WatchNet

    torch.manual_seed(seed)
    cfg = NetConfig(d_model=d_model, layers=layers, heads=2, dropout=0.0, motion_features=motion_features)
    net = WatchNet(cfg)
    with torch.no_grad():  # give the untrained head (and the zero-initialised motion branch) visible outputs
        net.head.weight.normal_(0.0, 0.3)
        if motion_features:
            net.embed_motion[2].weight.normal_(0.0, 0.3)
    return net.eval()


@functools.lru_cache(maxsize=1)
def tiny_model_path() -> Path:
    """Path of a tiny exported ONNX model (and its torch twin via :func:`tiny_net`)."""
    from training.export import export_onnx

    out = Path(tempfile.mkdtemp(prefix="watch_tiny_")) / "tiny.onnx"
    return export_onnx(tiny_net(), out)
