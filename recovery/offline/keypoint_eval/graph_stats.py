"""Parameter and multiply-accumulate counts read from an ONNX graph (for the paper's table).

MACs are counted for Conv, ConvTranspose, MatMul and Gemm (the "FLOPs" convention of the
ShuffleNetV2 and UGV-KPNet papers: one multiply-add = one FLOP; ``2 * macs`` counts the
operations separately). Element-wise ops, pooling, resizes and normalisations are not counted.
Shapes are taken from one onnxruntime run on a zero input (robust where static shape inference
stops at a Reshape), so every counted node's output is added as a graph output temporarily.
Parameters are the float initialisers of the exported graph (BatchNorm folded into the
convolutions by the exporter is then not counted separately).
Needs the ``onnx`` package (train extra) besides onnxruntime.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

COUNTED = ("Conv", "ConvTranspose", "MatMul", "Gemm")


def graph_stats(path: str | Path, height: int = 360, width: int = 640) -> dict[str, float]:
    """{"params": int, "macs": int, "params_m": M, "gflops": G multiply-adds} at 1x3xHxW."""
    import onnx
    import onnxruntime as ort

    model = onnx.load(str(path))
    g = model.graph
    float_types = {onnx.TensorProto.FLOAT, onnx.TensorProto.FLOAT16, onnx.TensorProto.DOUBLE,
                   onnx.TensorProto.BFLOAT16}
    inits = {i.name: tuple(i.dims) for i in g.initializer}
    params = sum(math.prod(i.dims) for i in g.initializer if i.data_type in float_types)
    nodes = [n for n in g.node if n.op_type in COUNTED]
    wanted: list[str] = []
    for n in nodes:
        for name in (n.input[0], n.input[1], n.output[0]):
            if name not in inits and name not in wanted:
                wanted.append(name)
    existing = {o.name for o in g.output}
    for name in wanted:
        if name not in existing:
            g.output.append(onnx.ValueInfoProto(name=name))
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    opts.log_severity_level = 3
    sess = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    input_name = sess.get_inputs()[0].name
    outs = sess.run(wanted, {input_name: np.zeros((1, 3, height, width), np.float32)})
    shape = {name: tuple(o.shape) for name, o in zip(wanted, outs, strict=True)} | inits
    macs = 0
    for n in nodes:
        attrs = {a.name: onnx.helper.get_attribute_value(a) for a in n.attribute}
        out = shape[n.output[0]]
        w = shape[n.input[1]]
        if n.op_type == "Conv":
            macs += math.prod(out) * math.prod(w[1:])  # out elements x (Cin/group) kh kw
        elif n.op_type == "ConvTranspose":
            macs += math.prod(shape[n.input[0]]) * math.prod(w[1:])  # in elements x Cout/g kh kw
        elif n.op_type == "MatMul":
            macs += math.prod(out) * shape[n.input[0]][-1]
        elif n.op_type == "Gemm":
            a = shape[n.input[0]]
            k = a[0] if attrs.get("transA", 0) else a[-1]
            macs += math.prod(out) * k
    return {"params": int(params), "macs": int(macs), "params_m": params / 1e6,
            "gflops": macs / 1e9}
