#!/usr/bin/env python3
"""Writes tests/fixtures/skeleton-probe.onnx: a model with the skeleton
classifier's contract (SPEC §3: input f32 [1, M=1, T=48, V=17, C=3], output
f32 [1, K] logits) whose K = 6 outputs are six chosen input elements, so the
Rust test can assert the exact tensor the code builds:

  0..2: nose (V=0) x, y, score at the first frame (T=0)
  3..5: left wrist (V=9) x, y, score at the last frame (T=47)

Needs the PyPI package `onnx`.  python scripts/make-skeleton-probe.py OUT.onnx
"""
import sys

import onnx
from onnx import TensorProto, helper

T, V, C = 48, 17, 3


def flat(t: int, v: int, c: int) -> int:
    return (t * V + v) * C + c


def main() -> None:
    picks = [flat(0, 0, 0), flat(0, 0, 1), flat(0, 0, 2), flat(47, 9, 0), flat(47, 9, 1), flat(47, 9, 2)]
    x = helper.make_tensor_value_info("skeleton", TensorProto.FLOAT, [1, 1, T, V, C])
    y = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, len(picks)])
    nodes = [
        helper.make_node("Reshape", ["skeleton", "shape"], ["flat"]),
        helper.make_node("Gather", ["flat", "picks"], ["logits"], axis=1),
    ]
    inits = [
        helper.make_tensor("shape", TensorProto.INT64, [2], [1, T * V * C]),
        helper.make_tensor("picks", TensorProto.INT64, [len(picks)], picks),
    ]
    graph = helper.make_graph(nodes, "skeleton-probe", [x], [y], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, sys.argv[1])


if __name__ == "__main__":
    main()
