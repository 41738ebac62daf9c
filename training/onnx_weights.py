"""A torch state dict read back out of an exported WATCH ONNX file.

The exporter names every bias and norm parameter after its module but stores each linear layer's
weight transposed under a generated name (``val_19``); the bias added right after the MatMul names
the layer. So a bundled model can seed a new training stage (``train.init_from = "...onnx"``) when
its ``.pt`` checkpoint is gone. :func:`state_dict_from_onnx` checks that every parameter of the net
described in the file's metadata is found, with its shape. (A net whose parameters are still at
their initial values may share one stored tensor between layers and is refused: only trained models
are read back.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from training.network import NetConfig, WatchNet


def net_config_from_onnx(path: str | Path) -> NetConfig:
    """The ``NetConfig`` stored in the file's ``net_config`` metadata."""
    meta = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
    return NetConfig(**json.loads(meta["net_config"]))


def state_dict_from_onnx(path: str | Path) -> tuple[dict[str, torch.Tensor], int]:
    """(state dict of ``WatchNet(net_config_from_onnx(path))``, the file's ``trained_steps``).

    Raises ValueError when a parameter of that net is missing from the graph or has another shape.
    """
    model = onnx.load(str(path))
    init = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for node in model.graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    state: dict[str, np.ndarray] = {k: v for k, v in init.items() if not k.startswith(("val_", "scalar_"))}
    for node in model.graph.node:
        if node.op_type != "MatMul" or node.input[1] not in init or init[node.input[1]].ndim != 2:
            continue
        adds = [n for n in consumers.get(node.output[0], []) if n.op_type == "Add"]
        bias = [i for n in adds for i in n.input if i.endswith(".bias") and i in init]
        if len(bias) == 1:
            state[bias[0][: -len(".bias")] + ".weight"] = init[node.input[1]].T
    net = WatchNet(net_config_from_onnx(path))
    expected = net.state_dict()
    missing = [k for k in expected if k not in state]
    wrong = [k for k in expected if k in state and tuple(state[k].shape) != tuple(expected[k].shape)]
    if missing or wrong:
        raise ValueError(f"{path}: parameters not recovered {missing[:5]}, of another shape {wrong[:5]}")
    meta = {p.key: p.value for p in model.metadata_props}
    tensors = {k: torch.from_numpy(np.array(state[k], copy=True)).to(expected[k].dtype) for k in expected}
    return tensors, int(meta.get("trained_steps", 0))
