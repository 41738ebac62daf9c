"""Load and validate the bundled WATCH ONNX model (onnxruntime, CPU, no torch).

A missing, unreadable or foreign file raises :class:`core.errors.ModelFileError` naming what is
wrong and what to do.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ModelFileError
from ..window_spec import CONDITIONS
from .output_layout import CONDITION_NAMES, OUTPUT_SIZE

FORMAT_NAME = "watch-onnx"
FORMAT_VERSION = 1
INPUT_NAMES: tuple[str, ...] = CONDITION_NAMES + ("valid",)
OUTPUT_NAME = "outputs"
DEFAULT_MODEL = Path(__file__).resolve().parent.parent / "assets" / "watch_small.onnx"
_FIX = "Reinstall the add-on, or export a model with `python -m training.export CKPT OUT.onnx`."


@dataclass
class ModelFile:
    """A validated model: the onnxruntime session and the metadata it carries."""

    path: Path
    session: object  # onnxruntime.InferenceSession
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def net_config(self) -> dict:
        return json.loads(self.metadata.get("net_config", "{}"))


def _expected_rank(name: str) -> int:
    return 2 if name == "valid" else 2 + len(CONDITIONS[name][0])


def load_model(path: str | os.PathLike | None = None, threads: int = 0) -> ModelFile:
    """Open ``path`` (default: the bundled core/assets/watch_small.onnx) on the CPU and check its I/O.

    threads: intra-op threads (0 = onnxruntime's default, all cores).
    """
    import onnxruntime as ort

    p = Path(path) if path is not None else DEFAULT_MODEL
    if not p.is_file():
        raise ModelFileError(f"The WATCH model file '{p}' does not exist. {_FIX}")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        sess = ort.InferenceSession(str(p), sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Fail/InvalidGraph/InvalidProtobuf types
        raise ModelFileError(
            f"The WATCH model file '{p}' is not a readable ONNX model ({exc}). {_FIX}"
        ) from exc
    check_session(sess, p)
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    if meta.get("format") not in (None, FORMAT_NAME):
        raise ModelFileError(f"'{p}' is a '{meta.get('format')}' model, not a WATCH model. {_FIX}")
    if int(meta.get("format_version", FORMAT_VERSION)) > FORMAT_VERSION:
        raise ModelFileError(
            f"'{p}' has model format version {meta['format_version']}, newer than this add-on reads "
            f"({FORMAT_VERSION}). Update the add-on."
        )
    return ModelFile(p, sess, meta)


def check_session(sess: object, path: Path) -> None:
    """Raise ModelFileError unless the session has the WATCH inputs and output."""
    inputs = {i.name: i for i in sess.get_inputs()}  # type: ignore[attr-defined]
    missing = [n for n in INPUT_NAMES if n not in inputs]
    extra = [n for n in inputs if n not in INPUT_NAMES]
    if missing or extra:
        raise ModelFileError(
            f"'{path}' does not have the WATCH model's inputs: missing {missing}, unexpected {extra}. {_FIX}"
        )
    for n in INPUT_NAMES:
        shape = inputs[n].shape
        if len(shape) != _expected_rank(n) or inputs[n].type != "tensor(float)":
            raise ModelFileError(
                f"'{path}': input '{n}' is {inputs[n].type} {shape}, not a WATCH input. {_FIX}"
            )
        fixed = shape[2:]
        want = CONDITIONS[n][0] if n != "valid" else ()
        if any(isinstance(a, int) and a != b for a, b in zip(fixed, want)):
            raise ModelFileError(
                f"'{path}': input '{n}' has per-frame shape {fixed}, expected {want}. {_FIX}"
            )
    outs = sess.get_outputs()  # type: ignore[attr-defined]
    if len(outs) != 1 or outs[0].name != OUTPUT_NAME:
        raise ModelFileError(f"'{path}' must have one output '{OUTPUT_NAME}'. {_FIX}")
    last = outs[0].shape[-1] if outs[0].shape else None
    if isinstance(last, int) and last != OUTPUT_SIZE:
        raise ModelFileError(
            f"'{path}' produces {last} values per frame; this add-on expects {OUTPUT_SIZE}. {_FIX}"
        )
