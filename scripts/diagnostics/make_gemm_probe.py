"""Writes the GEMM probe for `npm run bench` (which builds it on the fly): the generator's GEMM
shapes alone (weights as inputs), to measure the WASM-vs-native ratio of the matrix products.

    .venv/bin/python scripts/diagnostics/make_gemm_probe.py OUT.onnx
"""
import sys

import onnx
from onnx import TensorProto, helper

# chain of 8 MatMuls alternating [M,200]@[200,600] and [M,600]@[600,200]: the generator's GEMM shapes
a = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["M", 200])
w1 = helper.make_tensor_value_info("w1", TensorProto.FLOAT, [200, 600])
w2 = helper.make_tensor_value_info("w2", TensorProto.FLOAT, [600, 200])
y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["M", 200])
nodes, cur = [], "x"
for i in range(4):
    nodes.append(helper.make_node("MatMul", [cur, "w1"], [f"a{i}"]))
    nodes.append(helper.make_node("MatMul", [f"a{i}", "w2"], [f"b{i}" if i < 3 else "y"]))
    cur = f"b{i}"
g = helper.make_graph(nodes, "gemm_probe", [a, w1, w2], [y])
m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], producer_name="actformer gemm probe")
m.ir_version = 8
onnx.checker.check_model(m)
onnx.save(m, sys.argv[1] if len(sys.argv) > 1 else "gemm-probe.onnx")
