#!/usr/bin/env python3
"""Writes the RGB path's probe models into tests/fixtures/ (or OUTDIR):

  rgb-probe-ncthw.onnx  input f32 [1, 3, 4, 32, 32]   (SPEC §4's layout)
  rgb-probe-nthwc.onnx  input f32 [1, 4, 32, 32, 3]
      output "logits" f32 [1, 12288]: the input itself, flattened, so a
      test asserts every element of the clip tensor the code builds
      (sampled frames, crop, resize, scaling, layout) through ONNX Runtime.
  rgb-constant.onnx     input f32 [1, 3, 4, 32, 32], output [1, 2]: the
      logits [0, 8] whatever the clip (plus 0 x its mean, so the clip is
      read): a model that always says its second label, for the daemon
      test of cues with path = "rgb".

Needs the PyPI package `onnx`.  python scripts/make-rgb-probe.py [OUTDIR]
"""
import pathlib
import sys

import onnx
from onnx import TensorProto, helper

T, S = 4, 32


def save(model, path):
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def identity(shape, name):
    x = helper.make_tensor_value_info("clip", TensorProto.FLOAT, shape)
    y = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 3 * T * S * S])
    nodes = [helper.make_node("Reshape", ["clip", "shape"], ["logits"])]
    inits = [helper.make_tensor("shape", TensorProto.INT64, [2], [1, 3 * T * S * S])]
    graph = helper.make_graph(nodes, name, [x], [y], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def constant():
    x = helper.make_tensor_value_info("clip", TensorProto.FLOAT, [1, 3, T, S, S])
    y = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 2])
    nodes = [
        helper.make_node("ReduceMean", ["clip"], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["base", "nothing"], ["logits"]),
    ]
    inits = [
        helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
        helper.make_tensor("base", TensorProto.FLOAT, [1, 2], [0.0, 8.0]),
    ]
    graph = helper.make_graph(nodes, "rgb-constant", [x], [y], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def main() -> None:
    here = pathlib.Path(__file__).resolve().parent.parent
    out = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else here / "tests/fixtures"
    save(identity([1, 3, T, S, S], "rgb-probe-ncthw"), out / "rgb-probe-ncthw.onnx")
    save(identity([1, T, S, S, 3], "rgb-probe-nthwc"), out / "rgb-probe-nthwc.onnx")
    save(constant(), out / "rgb-constant.onnx")


if __name__ == "__main__":
    main()
