"""A vitped-detector-1 file (docs/DETECTOR.md) as a standard ONNX graph with
the same weights, for the ONNX Runtime peer (tools/bench_ort.py), and its
check against the TF.js fixture the engine is held to
(tests/fixtures/detector/nanodet-tfjs.json).

    tools/.venv-ort/bin/python tools/onnx_detector.py [DETECTOR] [OUT.onnx] [--frame WxH]

The graph takes `frames [B, H, W, 3]` of 0-255 RGB (float) at one frame
size, as vitped's detector session does: Resize (bilinear, half-pixel) to
the network input, the input scale, then the layers (Conv with the
activation after it, MaxPool, Concat, Resize, Add) in NCHW, and per head
`scores [B, cells, classes]` (sigmoid) and `bins [B, cells, 4, reg_max+1]`
(softmax), cells row-major. Frames come from ffmpeg (the fixture's PNGs,
decoded losslessly, as on the TF.js side).
"""

import json
import struct
import subprocess
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
FIXTURE = "tests/fixtures/detector/nanodet-tfjs.json"


def read_network(path, fmt):
    """A vitped network file's config and f32 tensors; `fmt` its format."""
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    if meta.get("format") != fmt:
        raise SystemExit(f"{path}: not a {fmt} file")
    dtypes = {"F32": np.float32, "F16": np.float16}
    tensors = {}
    for name, t in header.items():
        a, b = t["data_offsets"]
        tensors[name] = np.frombuffer(raw[8 + n + a : 8 + n + b], dtypes[t["dtype"]]).astype(np.float32)
        tensors[name] = tensors[name].reshape(t["shape"])
    return json.loads(meta["config"]), tensors


def read_detector(path):
    return read_network(path, "vitped-detector-1")


def builder():
    """An empty graph: its nodes and initializers, and `const(array)` and
    `op(kind, inputs, output=None, **attrs)`, each returning the value's name."""
    nodes, inits, k = [], [], [0]

    def const(a):
        k[0] += 1
        name = f"c{k[0]}"
        inits.append(numpy_helper.from_array(np.asarray(a), name))
        return name

    def op(kind, inputs, output=None, **attrs):
        k[0] += 1
        output = output or f"v{k[0]}"
        nodes.append(helper.make_node(kind, inputs, [output], **attrs))
        return output

    return nodes, inits, const, op


def export(path, out, frame):
    cfg, w = read_detector(path)
    nodes, inits, const, op = builder()
    inp = cfg["input"]
    x = op("Transpose", ["frames"], perm=[0, 3, 1, 2])
    if [frame[1], frame[0]] != [inp["height"], inp["width"]]:
        sizes = op("Concat", [op("Slice", [op("Shape", [x]), const(np.array([0], np.int64)),
                                           const(np.array([2], np.int64))]),
                              const(np.array([inp["height"], inp["width"]], np.int64))], axis=0)
        x = op("Resize", [x, "", "", sizes], mode="linear",
               coordinate_transformation_mode="half_pixel")
    values = {inp["name"]: op("Mul", [x, const(np.float32(inp["scale"]))])}
    for layer in cfg["layers"]:
        values[layer["output"]] = layer_op(layer, values, w, op, const)
    outputs = []
    for i, h in enumerate(cfg["heads"]):
        v, c, r = values[h["input"]], h["classes"], h["reg_max"] + 1
        cells = h["cells"][0] * h["cells"][1]
        nhwc = op("Transpose", [v], perm=[0, 2, 3, 1])
        scores = op("Slice", [nhwc, const(np.array([0], np.int64)), const(np.array([c], np.int64)),
                              const(np.array([3], np.int64))])
        scores = op("Sigmoid", [op("Reshape", [scores, const(np.array([0, cells, c], np.int64))])],
                    f"scores{i}")
        bins = op("Slice", [nhwc, const(np.array([c], np.int64)), const(np.array([c + 4 * r], np.int64)),
                            const(np.array([3], np.int64))])
        bins = op("Softmax", [op("Reshape", [bins, const(np.array([0, cells, 4, r], np.int64))])],
                  f"bins{i}", axis=-1)
        outputs += [helper.make_tensor_value_info(scores, TensorProto.FLOAT, ["B", cells, c]),
                    helper.make_tensor_value_info(bins, TensorProto.FLOAT, ["B", cells, 4, r])]
    graph = helper.make_graph(
        nodes, cfg.get("kind", "detector"),
        [helper.make_tensor_value_info("frames", TensorProto.FLOAT, ["B", frame[1], frame[0], 3])],
        outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="vitped tools/onnx_detector.py")
    onnx.checker.check_model(model)
    onnx.save(model, out)
    return cfg


def layer_op(layer, values, w, op, const):
    kind = layer["op"]
    if kind == "conv2d":
        if layer.get("batch_norm"):
            raise SystemExit(f"layer {layer['output']}: batch_norm is not exported here")
        weight = w[layer["weight"]].transpose(0, 3, 1, 2).copy()  # [cout, kh, kw, cin] -> OIHW
        inputs = [values[layer["input"]], const(weight)]
        if layer.get("bias"):
            inputs.append(const(w[layer["bias"]]))
        t, l, b, r = layer["pad"]
        y = op("Conv", inputs, kernel_shape=list(weight.shape[2:]), strides=layer["stride"],
               pads=[t, l, b, r], group=layer["groups"])
        act = layer.get("activation") or "none"
        if act == "leaky_relu":
            return op("LeakyRelu", [y], alpha=layer["slope"])
        if act == "relu":
            return op("Relu", [y])
        if act == "relu6":
            return op("Clip", [y, const(np.float32(0.0)), const(np.float32(6.0))])
        if act == "silu":
            return op("Mul", [y, op("Sigmoid", [y])])
        if act != "none":
            raise SystemExit(f"layer {layer['output']}: activation {act!r} is not known here")
        return y
    if kind == "max_pool2d":
        t, l, b, r = layer["pad"]
        return op("MaxPool", [values[layer["input"]]], kernel_shape=layer["kernel"],
                  strides=layer["stride"], pads=[t, l, b, r])
    if kind == "concat":
        return op("Concat", [values[v] for v in layer["inputs"]], axis=1)
    if kind == "add":
        return op("Add", [values[v] for v in layer["inputs"]])
    if kind == "resize_bilinear":
        x = values[layer["input"]]
        sizes = op("Concat", [op("Slice", [op("Shape", [x]), const(np.array([0], np.int64)),
                                           const(np.array([2], np.int64))]),
                              const(np.array(layer["size"], np.int64))], axis=0)
        return op("Resize", [x, "", "", sizes], mode="linear", coordinate_transformation_mode="half_pixel")
    raise SystemExit(f"layer {layer.get('output')}: op {kind!r} is not known here")


def read_frame(path, width, height):
    raw = subprocess.run(["ffmpeg", "-v", "error", "-i", path, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
                         check=True, capture_output=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(height, width, 3).astype(np.float32)


def check(onnx_path, fixture=FIXTURE):
    """The largest |ORT − TF.js| over the fixture's head values."""
    import onnxruntime as ort

    sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
    worst = 0.0
    for f in json.load(open(fixture))["frames"]:
        x = read_frame(f["file"], f["width"], f["height"])[None]
        outs = sess.run(None, {"frames": x})
        for i, h in enumerate(f["heads"]):
            scores, bins = outs[2 * i][0], outs[2 * i + 1][0]
            cells = np.array(h["sampled_cells"])
            worst = max(worst, np.abs(scores[:, 0] - np.array(h["person"])).max(),
                        np.abs(scores[cells].ravel() - np.array(h["sampled_scores"])).max(),
                        np.abs(bins[cells].ravel() - np.array(h["sampled_bins"])).max())
    return float(worst)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--frame")]
    frame = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--frame=")), "768x576")
    path = args[0] if args else "weights/nanodet-g-416.safetensors"
    out = args[1] if len(args) > 1 else "tools/.cache/bench-ort/nanodet-g-416.onnx"
    import os
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    export(path, out, tuple(int(v) for v in frame.split("x")))
    print(f"{out}: heads within {check(out):.2e} of TF.js (the fixture's values are rounded to 6 decimals)")
