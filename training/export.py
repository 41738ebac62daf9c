"""Export a trained WATCH network to ONNX: ``python -m training.export CKPT OUT.onnx``.

One self-contained file (``external_data=False``), dynamic batch and length (torch.onnx.export
with dynamo=True; the old exporter bakes the length in). Inputs are the conditions of
window_spec.CONDITIONS plus ``valid`` (B, L) float32; the output ``outputs`` is (B, L, OUTPUT_SIZE).
The file's metadata carries what core.model.model_file checks (format, output size, inputs).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import torch

from watch_blender.core.model.model_file import FORMAT_NAME, FORMAT_VERSION, INPUT_NAMES, OUTPUT_NAME
from watch_blender.core.model.output_layout import CONDITION_NAMES, OUTPUT_SIZE
from watch_blender.core.window_spec import CONDITIONS

from .network import NetConfig, WatchNet


def example_inputs(batch: int = 2, length: int = 16) -> tuple[torch.Tensor, ...]:
    """Random inputs (conditions..., valid) in INPUT_NAMES order."""
    g = torch.Generator().manual_seed(0)
    xs = [torch.randn((batch, length) + CONDITIONS[n][0], generator=g) for n in CONDITION_NAMES]
    return (*xs, torch.ones(batch, length))


def export_onnx(
    model: WatchNet, path: str | Path, metadata: dict[str, str] | None = None, opset: int = 18
) -> Path:
    """Write ``model`` (eval mode) to ``path`` as ONNX and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    batch = torch.export.Dim("batch", min=1, max=65536)
    length = torch.export.Dim("length", min=1, max=100_000)
    dyn = {n: {0: batch, 1: length} for n in INPUT_NAMES}
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's own deprecation chatter
        prog = torch.onnx.export(
            model,
            example_inputs(),
            input_names=list(INPUT_NAMES),
            output_names=[OUTPUT_NAME],
            dynamic_shapes=dyn,
            opset_version=opset,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    import onnx

    proto = prog.model_proto
    meta = {
        "format": FORMAT_NAME,
        "format_version": str(FORMAT_VERSION),
        "output_size": str(OUTPUT_SIZE),
        "net_config": json.dumps(model.cfg.to_dict()),
        **(metadata or {}),
    }
    del proto.metadata_props[:]
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, str(v)
    onnx.save_model(proto, str(path))
    return path


def load_checkpoint(path: str | Path) -> WatchNet:
    state = torch.load(path, map_location="cpu", weights_only=False)
    model = WatchNet(NetConfig(**state["net"]))
    model.load_state_dict(state["model"])
    return model.eval()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("output")
    ap.add_argument("--meta", action="append", default=[], metavar="KEY=VALUE", help="extra metadata")
    args = ap.parse_args(argv)
    state = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    meta = {"trained_steps": str(state["step"])}
    meta.update(dict(m.split("=", 1) for m in args.meta))
    out = export_onnx(load_checkpoint(args.checkpoint), args.output, meta)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
