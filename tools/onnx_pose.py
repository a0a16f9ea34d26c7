"""A vitped-pose-1 file (docs/POSE.md) as a standard ONNX graph with the
same weights, for the ONNX Runtime peer; its check against the TF.js
fixture the engine is held to (tests/fixtures/pose/movenet-lightning-tfjs.json);
and ONNX Runtime's crops/s on it, timed as `vitped bench` times.

    tools/.venv-ort/bin/python tools/onnx_pose.py [POSE] [OUT.onnx] [--bench]

The graph takes `image [B, 192, 192, 3]` of 0-255 RGB (float): the crops
vitped's session cuts from the frame itself (its first op), then the input
scale and offset, the layers in NCHW (Conv with its activation, Add,
Resize), and the four heads NHWC as the engine reads them: `heatmap` and
`center` through a sigmoid, `regress` and `offset` as they are. The
keypoint decoding after the heads is left out on both sides' timing but
vitped's (a few microseconds a crop).
"""

import json
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper

from onnx_detector import builder, layer_op, read_frame, read_network
from peer_inputs import time_runs, timed

OPSET = 17
FIXTURE = "tests/fixtures/pose/movenet-lightning-tfjs.json"
HEADS = [("heatmap", True), ("center", True), ("regress", False), ("offset", False)]


def export(path, out):
    cfg, w = read_network(path, "vitped-pose-1")
    nodes, inits, const, op = builder()

    inp, size = cfg["input"], cfg["input"]["size"]
    x = op("Transpose", ["image"], perm=[0, 3, 1, 2])
    scale = np.array(inp["scale"], np.float32).reshape(1, 3, 1, 1)
    offset = np.array(inp["offset"], np.float32).reshape(1, 3, 1, 1)
    values = {inp["name"]: op("Add", [op("Mul", [x, const(scale)]), const(offset)])}
    for layer in cfg["layers"]:
        values[layer["output"]] = layer_op(layer, values, w, op, const)
    outputs, cells = [], cfg["cells"]
    channels = {"heatmap": 17, "center": 1, "regress": 34, "offset": 34}
    for name, sigmoid in HEADS:
        y = op("Transpose", [values[cfg["heads"][name]]], perm=[0, 2, 3, 1])
        y = op("Sigmoid", [y], name) if sigmoid else op("Identity", [y], name)
        shape = ["B", cells, cells, channels[name]]
        outputs.append(helper.make_tensor_value_info(y, TensorProto.FLOAT, shape))
    graph = helper.make_graph(
        nodes, "movenet",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["B", size, size, 3])],
        outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="vitped tools/onnx_pose.py")
    onnx.checker.check_model(model)
    onnx.save(model, out)


def check(sess, fixture=FIXTURE):
    """Largest difference of each head from TF.js's, on the fixture's crops."""
    fx = json.load(open(fixture))
    every, worst = fx["sample_every"], {}
    for crop in fx["crops"]:
        image = read_frame(crop["file"], crop["width"], crop["height"])
        got = sess.run(None, {"image": image[None]})
        for (name, _), g in zip(HEADS, got):
            want = np.array(crop[name], np.float32)
            g = g[0].reshape(-1, g.shape[-1])
            # Large heads are sampled every `every` cells, small ones whole.
            g = (g if g.size == want.size else g[::every]).ravel()
            worst[name] = max(worst.get(name, 0.0), float(np.max(np.abs(g - want))))
    return worst


def rate(sess, batch, seconds=3.0):
    """Crops/s at the median run, with the runs' min and p90 (ms), timed
    as `vitped bench` times."""
    x = {"image": np.random.default_rng(0).uniform(0, 255, (batch, 192, 192, 3)).astype(np.float32)}
    return timed(batch, time_runs(lambda: sess.run(None, x), seconds))


def main():
    import onnxruntime as ort
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    path = args[0] if args else "weights/movenet-lightning.safetensors"
    out = args[1] if len(args) > 1 else "/tmp/movenet-lightning.onnx"
    export(path, out)
    print(f"wrote {out}")
    sess = ort.InferenceSession(out, providers=["CPUExecutionProvider"])
    print("largest |ORT - TF.js| per head:", {k: f"{v:.1e}" for k, v in check(sess).items()})
    if "--bench" in sys.argv:
        print(f"onnxruntime {ort.__version__}")
        for threads in [0, 2, 1]:
            opts = ort.SessionOptions()
            if threads:
                opts.intra_op_num_threads = threads
            s = ort.InferenceSession(out, opts, providers=["CPUExecutionProvider"])
            for batch in [1, 4, 8, 16]:
                t = rate(s, batch)
                label = threads or "default"
                print(f"ORT threads {label}: {batch:>2} crops a run: {t['rate']:.1f} crops/s "
                      f"(run min {t['ms_min']:.2f} ms, p90 {t['ms_p90']:.2f})", flush=True)


if __name__ == "__main__":
    main()
