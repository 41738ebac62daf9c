"""Build step: convert MediaPipe BlazePose's two .tflite models to ONNX for onnxruntime.

The add-on runs BlazePose with onnxruntime alone (core/perception/blazepose_onnx.py), because
mediapipe has no wheels for the Python of Blender 5.1+. The weights are not ours to ship as a
second copy: this script regenerates watch_blender/core/assets/blazepose/*.onnx from the mediapipe 0.10.21 wheel
(or from a folder named by $WATCH_BLAZEPOSE_TFLITE_DIR) at build time, in a few seconds.

The .tflite flatbuffer is read with the ``tflite`` package (its generated schema classes). Every
constant is folded at conversion time: DENSIFY (sparse float16 weights) and DEQUANTIZE (float16 ->
float32) become dense float32 initializers. The graph is rewritten in NCHW, the layout
onnxruntime's CPU kernels prefer, with a Transpose only after the NHWC input and before each 4-D
output, so the ONNX model has the same inputs and outputs (names, shapes, NHWC) as the .tflite one.

    python -m scripts.convert_blazepose [--out watch_blender/core/assets/blazepose] [--tflite-dir DIR] [--list-ops]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TFLITE_DIR_ENV = "WATCH_BLAZEPOSE_TFLITE_DIR"
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "watch_blender" / "core" / "assets" / "blazepose"
OPSET = 17
CONVERTER_VERSION = "1"

# model name -> (path inside the mediapipe package, outputs left out of the runtime model)
MODELS: dict[str, tuple[str, tuple[str, ...]]] = {
    "pose_detection": ("modules/pose_detection/pose_detection.tflite", ()),
    # Identity_2 is the 256x256 segmentation mask: the keypoint stage never uses it, and its
    # decoder is a sizeable share of the landmark model's time.
    "pose_landmark_full": ("modules/pose_landmark/pose_landmark_full.tflite", ("Identity_2",)),
}

# TFLite TensorType -> numpy dtype (schema.fbs order)
_TFLITE_DTYPE = {
    0: np.float32,
    1: np.float16,
    2: np.int32,
    3: np.uint8,
    4: np.int64,
    6: np.bool_,
    7: np.int16,
    9: np.int8,
    10: np.float64,
}
_NHWC_TO_NCHW = (0, 3, 1, 2)
_NCHW_TO_NHWC = (0, 2, 3, 1)
_AXIS_NHWC_TO_NCHW = {0: 0, 1: 2, 2: 3, 3: 1}


class ConversionError(RuntimeError):
    """The .tflite model holds something this converter does not handle."""


# --------------------------------------------------------------------------------------------------
# Reading the flatbuffer


@dataclass
class Tensor:
    name: str
    shape: tuple[int, ...]
    dtype: type
    data: np.ndarray | None  # constant value (dense, original layout) or None for activations
    sparsity: object | None = None  # tflite.SparsityParameters of a sparse constant
    quant: tuple[np.ndarray, np.ndarray, int] | None = None  # (scale, zero_point, axis)


@dataclass
class Op:
    kind: str
    inputs: list[int]
    outputs: list[int]
    options: dict = field(default_factory=dict)


@dataclass
class Graph:
    tensors: list[Tensor]
    ops: list[Op]
    inputs: list[int]
    outputs: list[int]


_OPTION_CLASSES = {
    "CONV_2D": "Conv2DOptions",
    "DEPTHWISE_CONV_2D": "DepthwiseConv2DOptions",
    "ADD": "AddOptions",
    "MUL": "MulOptions",
    "MAX_POOL_2D": "Pool2DOptions",
    "AVERAGE_POOL_2D": "Pool2DOptions",
    "RESIZE_BILINEAR": "ResizeBilinearOptions",
    "CONCATENATION": "ConcatenationOptions",
    "RESHAPE": "ReshapeOptions",
    "DEPTH_TO_SPACE": "DepthToSpaceOptions",
}
_OPTION_FIELDS = (
    "Padding",
    "StrideH",
    "StrideW",
    "DilationHFactor",
    "DilationWFactor",
    "FusedActivationFunction",
    "DepthMultiplier",
    "FilterHeight",
    "FilterWidth",
    "AlignCorners",
    "HalfPixelCenters",
    "Axis",
    "BlockSize",
)


def _options(tfl, op, kind: str) -> dict:
    cls_name = _OPTION_CLASSES.get(kind)
    table = op.BuiltinOptions()
    if cls_name is None or table is None:
        return {}
    opts = getattr(tfl, cls_name)()
    opts.Init(table.Bytes, table.Pos)
    out = {f: getattr(opts, f)() for f in _OPTION_FIELDS if hasattr(opts, f)}
    if kind == "RESHAPE" and opts.NewShapeLength():
        out["NewShape"] = opts.NewShapeAsNumpy().astype(np.int64)
    return out


def _buffer_bytes(model, buf: bytes, index: int) -> bytes:
    b = model.Buffers(index)
    if b is None:
        return b""
    if b.DataLength():
        return b.DataAsNumpy().tobytes()
    # Models over 2 GB keep buffers outside the flatbuffer (offset/size); harmless to support.
    offset, size = (b.Offset(), b.Size()) if hasattr(b, "Offset") else (0, 0)
    return buf[offset : offset + size] if offset > 1 and size else b""


def read_tflite(path: str | os.PathLike) -> Graph:
    """Parse a single-subgraph .tflite file into plain Python/numpy objects."""
    try:
        import tflite as tfl
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConversionError(
            f"the 'tflite' package is needed to read {path}: pip install tflite==2.18.0"
        ) from exc
    buf = Path(path).read_bytes()
    model = tfl.Model.GetRootAsModel(buf, 0)
    if model.SubgraphsLength() != 1:
        raise ConversionError(f"{path}: expected one subgraph, found {model.SubgraphsLength()}")
    g = model.Subgraphs(0)
    tensors = []
    for i in range(g.TensorsLength()):
        t = g.Tensors(i)
        if t.Type() not in _TFLITE_DTYPE:
            raise ConversionError(f"{path}: tensor {i} has unsupported TFLite type {t.Type()}")
        dtype = _TFLITE_DTYPE[t.Type()]
        shape = tuple(int(s) for s in t.ShapeAsNumpy()) if t.ShapeLength() else ()
        raw = _buffer_bytes(model, buf, t.Buffer())
        sparsity = t.Sparsity()
        data = None
        if raw:
            data = np.frombuffer(raw, dtype=dtype).copy()
            if sparsity is None:
                data = data.reshape(shape)
        quant = None
        q = t.Quantization()
        if q is not None and q.ScaleLength():
            zp = q.ZeroPointAsNumpy() if q.ZeroPointLength() else np.zeros(q.ScaleLength(), np.int64)
            quant = (q.ScaleAsNumpy().astype(np.float32), zp.astype(np.int64), q.QuantizedDimension())
        tensors.append(Tensor(t.Name().decode(), shape, dtype, data, sparsity, quant))
    ops = []
    for i in range(g.OperatorsLength()):
        op = g.Operators(i)
        code = model.OperatorCodes(op.OpcodeIndex())
        kind = tfl.opcode2name(max(code.BuiltinCode(), code.DeprecatedBuiltinCode()))
        ins = [int(j) for j in op.InputsAsNumpy()] if op.InputsLength() else []
        outs = [int(j) for j in op.OutputsAsNumpy()]
        ops.append(Op(kind, ins, outs, _options(tfl, op, kind)))
    return Graph(tensors, ops, [int(j) for j in g.InputsAsNumpy()], [int(j) for j in g.OutputsAsNumpy()])


def op_histogram(graph: Graph) -> dict[str, int]:
    counts: dict[str, int] = {}
    for op in graph.ops:
        counts[op.kind] = counts.get(op.kind, 0) + 1
    return dict(sorted(counts.items()))


# --------------------------------------------------------------------------------------------------
# Constant folding: DENSIFY and DEQUANTIZE


def _index_vector(tfl, table, kind: int) -> np.ndarray:
    cls = {1: tfl.Int32Vector, 2: tfl.Uint16Vector, 3: tfl.Uint8Vector}.get(kind)
    if cls is None or table is None:
        raise ConversionError(f"unsupported sparse index vector type {kind}")
    vec = cls()
    vec.Init(table.Bytes, table.Pos)
    return vec.ValuesAsNumpy().astype(np.int64) if vec.ValuesLength() else np.zeros(0, np.int64)


def densify(values: np.ndarray, shape: tuple[int, ...], sparsity) -> np.ndarray:
    """Dense array (shape) from TFLite's sparse storage (values + SparsityParameters).

    Walks the storage levels in traversal order the way TFLite's FormatConverter does: a DENSE
    level of size s multiplies the running position by s; a SPARSE_CSR level expands each
    position p into array_indices[array_segments[p]:array_segments[p+1]]. Block dimensions
    (block_map) are level coordinates that fold back into their original dimension.
    """
    import tflite as tfl

    order = sparsity.TraversalOrderAsNumpy().astype(np.int64)
    block_map = (
        sparsity.BlockMapAsNumpy().astype(np.int64) if sparsity.BlockMapLength() else np.zeros(0, np.int64)
    )
    rank = len(shape)
    n_levels = len(order)
    pos = np.zeros(1, np.int64)
    coords = np.zeros((1, n_levels), np.int64)
    sizes = []
    for level in range(n_levels):
        dm = sparsity.DimMetadata(level)
        if dm.Format() == tfl.DimensionType.DENSE:
            s = dm.DenseSize()
            sizes.append(s)
            pos = (pos[:, None] * s + np.arange(s)[None, :]).reshape(-1)
            coords = np.repeat(coords, s, axis=0)
            coords[:, level] = np.tile(np.arange(s), len(coords) // s)
        else:
            seg = _index_vector(tfl, dm.ArraySegments(), dm.ArraySegmentsType())
            ind = _index_vector(tfl, dm.ArrayIndices(), dm.ArrayIndicesType())
            starts, counts = seg[pos], seg[pos + 1] - seg[pos]
            # positions starts[k] .. starts[k] + counts[k] - 1, for every k, in order
            offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            new_pos = np.repeat(starts, counts) + offsets
            coords = np.repeat(coords, counts, axis=0)
            coords[:, level] = ind[new_pos]
            pos = new_pos
            sizes.append(None)
    if len(pos) != len(values):
        raise ConversionError(f"sparse tensor: {len(values)} values but the index holds {len(pos)}")
    dense_idx = np.zeros((len(pos), rank), np.int64)
    for level in range(rank):
        dense_idx[:, order[level]] = coords[:, level]
    for b, dim in enumerate(block_map):
        # level rank + b is the inner (block) coordinate of dimension dim
        level = int(np.nonzero(order == rank + b)[0][0])
        bsize = sparsity.DimMetadata(level).DenseSize()
        dense_idx[:, dim] = dense_idx[:, dim] * bsize + coords[:, level]
    out = np.zeros(shape, values.dtype)
    out[tuple(dense_idx.T)] = values
    return out


def _dequantize(t: Tensor, data: np.ndarray) -> np.ndarray:
    if data.dtype == np.float16:
        return data.astype(np.float32)
    if t.quant is None:
        raise ConversionError(f"DEQUANTIZE of {t.name}: integer tensor without quantization parameters")
    scale, zero, axis = t.quant
    shape = [1] * data.ndim
    if len(scale) > 1:
        shape[axis] = len(scale)
    return ((data.astype(np.float32) - zero.reshape(shape)) * scale.reshape(shape)).astype(np.float32)


# --------------------------------------------------------------------------------------------------
# Emitting ONNX


def _same_pads(
    in_hw: tuple[int, int], kernel: tuple[int, int], stride: tuple[int, int], dil: tuple[int, int]
):
    """TensorFlow's SAME padding as ONNX pads [top, left, bottom, right]."""
    begin, end = [], []
    for n, k, s, d in zip(in_hw, kernel, stride, dil):
        out = -(-n // s)
        total = max((out - 1) * s + (k - 1) * d + 1 - n, 0)
        begin.append(total // 2)
        end.append(total - total // 2)
    return begin + end


class _Emitter:
    """Walks the TFLite ops in order and writes the equivalent NCHW ONNX nodes."""

    def __init__(self, graph: Graph):
        from onnx import helper, numpy_helper

        self.h, self.nh = helper, numpy_helper
        self.g = graph
        self.nodes: list = []
        self.inits: list = []
        self.const: dict[int, np.ndarray] = {}  # folded constants, original (NHWC) layout
        self.name: dict[int, str] = {}  # tensor -> ONNX value name
        self.nchw: set[int] = set()  # activations stored as NCHW in the ONNX graph
        self._n = 0
        for i, t in enumerate(graph.tensors):
            if t.data is not None:
                self.const[i] = t.data if t.sparsity is None else None  # sparse: only via DENSIFY

    def fresh(self, hint: str) -> str:
        self._n += 1
        return f"{hint}_{self._n}"

    def add_init(self, array: np.ndarray, hint: str) -> str:
        name = self.fresh(hint)
        self.inits.append(self.nh.from_array(np.ascontiguousarray(array), name))
        return name

    def node(self, op: str, inputs: list[str], hint: str, **attrs) -> str:
        out = self.fresh(hint)
        self.nodes.append(self.h.make_node(op, inputs, [out], name=out, **attrs))
        return out

    def value(self, i: int) -> str:
        if i in self.name:
            return self.name[i]
        if self.const.get(i) is not None:
            # a constant used as an activation operand (not by these graphs' ops)
            data = self.const[i]
            if data.ndim == 4:
                data = data.transpose(_NHWC_TO_NCHW)
                self.nchw.add(i)
            self.name[i] = self.add_init(data.astype(_onnx_float(data)), "const")
            return self.name[i]
        raise ConversionError(f"tensor {i} ({self.g.tensors[i].name}) is used before it is produced")

    def const_of(self, i: int, op: Op) -> np.ndarray:
        v = self.const.get(i)
        if v is None:
            raise ConversionError(f"{op.kind}: input {self.g.tensors[i].name} must be a constant")
        return v

    def activation(self, x: str, code: int, hint: str) -> str:
        if code == 0:
            return x
        if code == 1:
            return self.node("Relu", [x], hint)
        if code in (2, 3):
            lo, hi = (-1.0, 1.0) if code == 2 else (0.0, 6.0)
            lo_n = self.add_init(np.array(lo, np.float32), "clip_lo")
            hi_n = self.add_init(np.array(hi, np.float32), "clip_hi")
            return self.node("Clip", [x, lo_n, hi_n], hint)
        if code == 4:
            return self.node("Tanh", [x], hint)
        raise ConversionError(f"unsupported fused activation {code}")

    def set_out(self, op: Op, name: str, nchw: bool) -> None:
        self.name[op.outputs[0]] = name
        if nchw:
            self.nchw.add(op.outputs[0])

    def as_nhwc(self, i: int) -> str:
        x = self.value(i)
        return self.node("Transpose", [x], "to_nhwc", perm=list(_NCHW_TO_NHWC)) if i in self.nchw else x

    # ---- ops ----------------------------------------------------------------------------------

    def emit(self, op: Op) -> None:
        fn = getattr(self, "op_" + op.kind.lower(), None)
        if fn is None:
            raise ConversionError(f"TFLite op {op.kind} is not supported by this converter")
        fn(op)

    def op_densify(self, op: Op) -> None:
        t = self.g.tensors[op.inputs[0]]
        if t.sparsity is None or t.data is None:
            raise ConversionError(f"DENSIFY of {t.name}: not a sparse constant")
        self.const[op.outputs[0]] = densify(t.data, t.shape, t.sparsity)

    def op_dequantize(self, op: Op) -> None:
        t = self.g.tensors[op.inputs[0]]
        self.const[op.outputs[0]] = _dequantize(t, self.const_of(op.inputs[0], op))

    def _conv(self, op: Op, depthwise: bool) -> None:
        o = op.options
        x_i = op.inputs[0]
        w = self.const_of(op.inputs[1], op).astype(np.float32)
        in_shape = self.g.tensors[x_i].shape  # NHWC
        kh, kw = w.shape[1], w.shape[2]
        if depthwise:
            # TFLite [1, kh, kw, C*M] -> ONNX [C*M, 1, kh, kw], one group per input channel
            group = in_shape[3]
            w_onnx = w.transpose(3, 0, 1, 2)
        else:
            group = 1
            w_onnx = w.transpose(0, 3, 1, 2)  # OHWI -> OIHW
        stride = (o["StrideH"], o["StrideW"])
        dil = (o.get("DilationHFactor", 1), o.get("DilationWFactor", 1))
        pads = [0, 0, 0, 0] if o["Padding"] == 1 else _same_pads(in_shape[1:3], (kh, kw), stride, dil)
        inputs = [self.value(x_i), self.add_init(w_onnx, "w")]
        if len(op.inputs) > 2 and op.inputs[2] >= 0:
            inputs.append(self.add_init(self.const_of(op.inputs[2], op).astype(np.float32), "b"))
        y = self.node(
            "Conv",
            inputs,
            "dwconv" if depthwise else "conv",
            kernel_shape=[kh, kw],
            strides=list(stride),
            dilations=list(dil),
            pads=pads,
            group=group,
        )
        self.set_out(op, self.activation(y, o.get("FusedActivationFunction", 0), "act"), True)

    def op_conv_2d(self, op: Op) -> None:
        self._conv(op, depthwise=False)

    def op_depthwise_conv_2d(self, op: Op) -> None:
        # any depth multiplier M: TFLite's output channel c*M + m reads input channel c, which is
        # ONNX's grouped conv with C groups of M outputs each
        self._conv(op, depthwise=True)

    def op_pad(self, op: Op) -> None:
        x_i = op.inputs[0]
        p = self.const_of(op.inputs[1], op).astype(np.int64)  # (rank, 2) in NHWC order
        if x_i in self.nchw:
            p = p[list(_NHWC_TO_NCHW)]
        pads = self.add_init(np.concatenate([p[:, 0], p[:, 1]]), "pads")
        self.set_out(op, self.node("Pad", [self.value(x_i), pads], "pad", mode="constant"), x_i in self.nchw)

    def _binary(self, op: Op, onnx_op: str) -> None:
        a_i, b_i = op.inputs[:2]
        layout_nchw = a_i in self.nchw or b_i in self.nchw
        names = []
        for i in (a_i, b_i):
            if i in self.name or i in self.nchw:
                names.append(self.value(i))
                continue
            c = self.const.get(i)
            if c is not None and layout_nchw:
                c = c.reshape((1,) * (4 - c.ndim) + c.shape).transpose(_NHWC_TO_NCHW)
                names.append(self.add_init(c.astype(np.float32), "const"))
            else:
                names.append(self.value(i))
        y = self.node(onnx_op, names, onnx_op.lower())
        self.set_out(op, self.activation(y, op.options.get("FusedActivationFunction", 0), "act"), layout_nchw)

    def op_add(self, op: Op) -> None:
        self._binary(op, "Add")

    def op_mul(self, op: Op) -> None:
        self._binary(op, "Mul")

    def _unary(self, op: Op, onnx_op: str, **attrs) -> None:
        x_i = op.inputs[0]
        self.set_out(op, self.node(onnx_op, [self.value(x_i)], onnx_op.lower(), **attrs), x_i in self.nchw)

    def op_logistic(self, op: Op) -> None:
        self._unary(op, "Sigmoid")

    def op_relu(self, op: Op) -> None:
        self._unary(op, "Relu")

    def op_relu6(self, op: Op) -> None:
        x_i = op.inputs[0]
        self.set_out(op, self.activation(self.value(x_i), 3, "relu6"), x_i in self.nchw)

    def op_max_pool_2d(self, op: Op) -> None:
        o = op.options
        x_i = op.inputs[0]
        k, s = (o["FilterHeight"], o["FilterWidth"]), (o["StrideH"], o["StrideW"])
        in_hw = self.g.tensors[x_i].shape[1:3]
        pads = [0, 0, 0, 0] if o["Padding"] == 1 else _same_pads(in_hw, k, s, (1, 1))
        y = self.node(
            "MaxPool", [self.value(x_i)], "maxpool", kernel_shape=list(k), strides=list(s), pads=pads
        )
        self.set_out(op, self.activation(y, o.get("FusedActivationFunction", 0), "act"), True)

    def op_resize_bilinear(self, op: Op) -> None:
        o = op.options
        x_i = op.inputs[0]
        n, _, _, c = self.g.tensors[x_i].shape
        oh, ow = (int(v) for v in self.const_of(op.inputs[1], op))
        if o.get("AlignCorners"):
            mode = "align_corners"
        elif o.get("HalfPixelCenters"):
            mode = "half_pixel"
        else:
            mode = "asymmetric"
        sizes = self.add_init(np.array([n, c, oh, ow], np.int64), "sizes")
        y = self.node(
            "Resize",
            [self.value(x_i), "", "", sizes],
            "resize",
            mode="linear",
            coordinate_transformation_mode=mode,
        )
        self.set_out(op, y, True)

    def op_depth_to_space(self, op: Op) -> None:
        # TF's depth_to_space reads channel (i*bs + j)*C + c for offset (i, j): ONNX's DCR mode
        y = self.node(
            "DepthToSpace", [self.value(op.inputs[0])], "d2s", blocksize=op.options["BlockSize"], mode="DCR"
        )
        self.set_out(op, y, True)

    def op_reshape(self, op: Op) -> None:
        x_i = op.inputs[0]
        out_shape = np.array(self.g.tensors[op.outputs[0]].shape, np.int64)
        x = self.as_nhwc(x_i)  # reshape follows NHWC element order
        y = self.node("Reshape", [x, self.add_init(out_shape, "shape")], "reshape")
        if len(out_shape) == 4:
            y = self.node("Transpose", [y], "to_nchw", perm=list(_NHWC_TO_NCHW))
        self.set_out(op, y, len(out_shape) == 4)

    def op_concatenation(self, op: Op) -> None:
        axis = op.options.get("Axis", 0)
        rank = len(self.g.tensors[op.outputs[0]].shape)
        axis = axis % rank
        nchw = all(i in self.nchw for i in op.inputs)
        if nchw:
            axis = _AXIS_NHWC_TO_NCHW[axis]
            names = [self.value(i) for i in op.inputs]
        else:
            names = [self.as_nhwc(i) for i in op.inputs]
        y = self.node("Concat", names, "concat", axis=axis)
        self.set_out(op, self.activation(y, op.options.get("FusedActivationFunction", 0), "act"), nchw)


def _onnx_float(a: np.ndarray) -> type:
    return np.float32 if np.issubdtype(a.dtype, np.floating) else a.dtype.type


def _live_ops(graph: Graph, outputs: list[int]) -> list[Op]:
    """The ops needed for outputs, in their original order."""
    producer = {o: k for k, op in enumerate(graph.ops) for o in op.outputs}
    need, stack = set(), list(outputs)
    while stack:
        t = stack.pop()
        k = producer.get(t)
        if k is None or k in need:
            continue
        need.add(k)
        stack.extend(i for i in graph.ops[k].inputs if i >= 0)
    return [op for k, op in enumerate(graph.ops) if k in need]


def to_onnx(graph: Graph, drop_outputs: tuple[str, ...] = (), doc: str = "", metadata: dict | None = None):
    """onnx.ModelProto equivalent to graph (NHWC inputs/outputs as in the .tflite, NCHW inside)."""
    from onnx import TensorProto, checker, helper

    names = {graph.tensors[i].name for i in graph.outputs}
    unknown = set(drop_outputs) - names
    if unknown:
        raise ConversionError(f"no output named {sorted(unknown)}; outputs are {sorted(names)}")
    outputs = [i for i in graph.outputs if graph.tensors[i].name not in drop_outputs]
    em = _Emitter(graph)
    graph_inputs = []
    for i in graph.inputs:
        t = graph.tensors[i]
        graph_inputs.append(helper.make_tensor_value_info(t.name, TensorProto.FLOAT, list(t.shape)))
        if len(t.shape) == 4:
            em.name[i] = em.node("Transpose", [t.name], "to_nchw", perm=list(_NHWC_TO_NCHW))
            em.nchw.add(i)
        else:
            em.name[i] = t.name
    for op in _live_ops(graph, outputs):
        em.emit(op)
    graph_outputs = []
    for i in outputs:
        t = graph.tensors[i]
        x = em.as_nhwc(i)
        em.nodes.append(helper.make_node("Identity", [x], [t.name], name=t.name + "_out"))
        graph_outputs.append(helper.make_tensor_value_info(t.name, TensorProto.FLOAT, list(t.shape)))
    g = helper.make_graph(em.nodes, "blazepose", graph_inputs, graph_outputs, em.inits)
    model = helper.make_model(
        g,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="watch-convert-blazepose",
        doc_string=doc,
    )
    model.ir_version = 8  # onnxruntime releases from 1.14 on read IR 8
    for k, v in (metadata or {}).items():
        model.metadata_props.add(key=k, value=str(v))
    checker.check_model(model)
    return model


# --------------------------------------------------------------------------------------------------
# Files


def find_tflite_dir() -> Path | None:
    """Folder holding the two .tflite files: $WATCH_BLAZEPOSE_TFLITE_DIR, else the mediapipe wheel.

    Returns a folder laid out like the mediapipe package (modules/pose_detection/...), or a flat
    folder with both files, or None when neither exists. mediapipe itself is not imported.
    """
    env = os.environ.get(TFLITE_DIR_ENV)
    if env:
        return Path(env)
    spec = importlib.util.find_spec("mediapipe")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def tflite_path(name: str, tflite_dir: str | os.PathLike | None = None) -> Path:
    """Path of model ``name`` (a key of MODELS); FileNotFoundError saying where it looked."""
    base = Path(tflite_dir) if tflite_dir is not None else find_tflite_dir()
    rel = MODELS[name][0]
    tried = []
    if base is not None:
        for p in (base / rel, base / Path(rel).name):
            if p.is_file():
                return p
            tried.append(str(p))
    raise FileNotFoundError(
        f"{Path(rel).name} not found (looked in {tried or 'no folder'}). Install mediapipe==0.10.21 "
        f"(pip install --no-deps mediapipe==0.10.21) or set {TFLITE_DIR_ENV} to a folder holding the .tflite files."
    )


def convert_model(src: str | os.PathLike, dst: str | os.PathLike, drop_outputs: tuple[str, ...] = ()) -> Path:
    """Convert one .tflite file to ONNX at dst; returns dst."""
    import onnx

    src, dst = Path(src), Path(dst)
    graph = read_tflite(src)
    meta = {
        "source": src.name,
        "source_sha256": hashlib.sha256(src.read_bytes()).hexdigest(),
        "converter_version": CONVERTER_VERSION,
        "dropped_outputs": ",".join(drop_outputs),
    }
    model = to_onnx(
        graph, drop_outputs, doc=f"Converted from {src.name} by scripts/convert_blazepose.py", metadata=meta
    )
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(".tmp")
    onnx.save_model(model, str(tmp))
    tmp.replace(dst)  # readers never see a half-written file
    return dst


def convert_all(
    out_dir: str | os.PathLike = DEFAULT_OUT,
    tflite_dir: str | os.PathLike | None = None,
    full_outputs: bool = False,
) -> dict[str, Path]:
    """Convert both models into out_dir/<name>.onnx. full_outputs keeps the segmentation output."""
    out = {}
    for name, (_, drop) in MODELS.items():
        out[name] = convert_model(
            tflite_path(name, tflite_dir), Path(out_dir) / f"{name}.onnx", () if full_outputs else drop
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--out", default=str(DEFAULT_OUT), help="output folder (default watch_blender/core/assets/blazepose)"
    )
    ap.add_argument(
        "--tflite-dir",
        default=None,
        help=f"folder with the .tflite files (default ${TFLITE_DIR_ENV} or mediapipe)",
    )
    ap.add_argument(
        "--full-outputs", action="store_true", help="keep the landmark model's segmentation output"
    )
    ap.add_argument("--list-ops", action="store_true", help="print each model's TFLite ops and exit")
    args = ap.parse_args(argv)
    try:
        if args.list_ops:
            for name in MODELS:
                print(name, op_histogram(read_tflite(tflite_path(name, args.tflite_dir))))
            return 0
        for name, path in convert_all(args.out, args.tflite_dir, args.full_outputs).items():
            print(f"{name}: {path} ({path.stat().st_size / 1e6:.1f} MB)")
    except (FileNotFoundError, ConversionError) as exc:
        print(f"convert_blazepose: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
