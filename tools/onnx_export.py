"""A vitped-1 file (docs/FORMAT.md) as a standard ONNX graph with the same
weights: the peer ONNX Runtime runs in tools/bench_ort.py.

    tools/.venv-ort/bin/python tools/onnx_export.py MODEL.safetensors OUT.onnx

Only standard ONNX ops (opset 17): MatMul + Add for linear layers,
LayerNormalization, GELU written out with Erf (or Tanh), attention as
MatMul / Softmax over [B, heads, N, dh], Conv for the tubelet embedding,
LSTM for the lstm fusion. ONNX Runtime's own graph optimisations fuse these
back (Gelu, attention, MatMul+Add), as they do for models exported from
PyTorch. Anything the exporter does not know stops it, naming the key.
Inputs keep the vitped names and shapes, batch axis free; the output is
`probability [B]`.
"""

import json
import math
import struct
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

def _config_module():
    # The Keras reference's config helpers, without importing Keras.
    import importlib.util
    import os
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "vitped_keras", "config.py")
    spec = importlib.util.spec_from_file_location("vitped_config", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


C = _config_module()

OPSET = 17


def read_vitped(path):
    """The config (defaults filled in) and the tensors of a vitped-1 file."""
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    if "vitped.config" not in meta:
        raise SystemExit(f"{path}: not a vitped-1 file (no vitped.config)")
    dtypes = {"F32": np.float32, "F16": np.float16}
    tensors = {}
    for name, t in header.items():
        if t["dtype"] not in dtypes:
            raise SystemExit(f"{path}: tensor {name}: dtype {t['dtype']} not supported here")
        a, b = t["data_offsets"]
        buf = np.frombuffer(raw[8 + n + a : 8 + n + b], dtypes[t["dtype"]])
        tensors[name] = buf.astype(np.float32).reshape(t["shape"])
    return C.load(meta["vitped.config"]), tensors


class Graph:
    """ONNX nodes and initialisers, named as they are made."""

    def __init__(self, tensors, eps, gelu):
        self.w, self.eps, self.gelu_kind = tensors, eps, gelu
        self.nodes, self.inits, self.used, self.k = [], [], set(), 0

    def name(self, hint):
        self.k += 1
        return f"{hint}_{self.k}"

    def const(self, array, hint="c"):
        n = self.name(hint)
        self.inits.append(numpy_helper.from_array(np.asarray(array), n))
        return n

    def param(self, key):
        if key not in self.w:
            raise SystemExit(f"tensor {key} is missing from the file")
        self.used.add(key)
        return self.w[key]

    def op(self, kind, inputs, hint=None, outputs=1, **attrs):
        outs = [self.name(hint or kind.lower()) for _ in range(outputs)]
        self.nodes.append(helper.make_node(kind, inputs, outs, **attrs))
        return outs[0] if outputs == 1 else outs

    def linear(self, x, prefix):
        w = self.param(f"{prefix}.weight")
        y = self.op("MatMul", [x, self.const(w.T.copy(), prefix + ".wT")])
        if f"{prefix}.bias" in self.w:
            y = self.op("Add", [y, self.const(self.param(f"{prefix}.bias"), prefix + ".b")])
        return y

    def gelu(self, x):
        if self.gelu_kind == "erf":
            e = self.op("Erf", [self.op("Div", [x, self.const(np.float32(math.sqrt(2)))])])
            return self.op("Mul", [self.op("Mul", [x, self.const(np.float32(0.5))]),
                                   self.op("Add", [e, self.const(np.float32(1))])])
        c = np.float32(math.sqrt(2 / math.pi))
        x3 = self.op("Mul", [self.op("Mul", [x, x]), x])
        inner = self.op("Add", [x, self.op("Mul", [x3, self.const(np.float32(0.044715))])])
        t = self.op("Tanh", [self.op("Mul", [inner, self.const(c)])])
        return self.op("Mul", [self.op("Mul", [x, self.const(np.float32(0.5))]),
                               self.op("Add", [t, self.const(np.float32(1))])])

    def norm(self, x, prefix):
        return self.op("LayerNormalization",
                       [x, self.const(self.param(f"{prefix}.weight")),
                        self.const(self.param(f"{prefix}.bias"))], axis=-1, epsilon=self.eps)

    def heads(self, x, heads, dh, perm):
        r = self.op("Reshape", [x, self.const(np.array([0, 0, heads, dh], np.int64))])
        return self.op("Transpose", [r], perm=perm)

    def mha(self, h, p, d, heads, tokens, causal):
        dh = d // heads
        q = self.heads(self.linear(h, f"{p}.q"), heads, dh, [0, 2, 1, 3])
        k = self.heads(self.linear(h, f"{p}.k"), heads, dh, [0, 2, 3, 1])
        v = self.heads(self.linear(h, f"{p}.v"), heads, dh, [0, 2, 1, 3])
        s = self.op("Mul", [self.op("MatMul", [q, k]), self.const(np.float32(1 / math.sqrt(dh)))])
        if causal:
            mask = np.triu(np.full((tokens, tokens), -np.inf, np.float32), 1)
            s = self.op("Add", [s, self.const(mask, "causal")])
        o = self.op("MatMul", [self.op("Softmax", [s], axis=-1), v])
        o = self.op("Transpose", [o], perm=[0, 2, 1, 3])
        o = self.op("Reshape", [o, self.const(np.array([0, 0, d], np.int64))])
        return self.linear(o, f"{p}.o")

    def encoder(self, x, p, d, heads, layers, mlp, tokens, causal=False):
        for i in range(layers):
            b = f"{p}.blocks.{i}"
            x = self.op("Add", [x, self.mha(self.norm(x, f"{b}.norm1"), f"{b}.attn", d, heads,
                                            tokens, causal)])
            h = self.linear(self.gelu(self.linear(self.norm(x, f"{b}.norm2"), f"{b}.mlp.fc1")),
                            f"{b}.mlp.fc2")
            if mlp == "gelu_both":
                h = self.gelu(h)
            elif mlp != "standard":
                raise SystemExit(f"mlp {mlp!r} is not known here")
            x = self.op("Add", [x, h])
        return self.norm(x, f"{p}.norm")

    def cls_and_positions(self, x, cls, pos, p, tokens, d):
        """[G, N, d] tokens with the CLS prepended and positions added."""
        if cls:
            token = self.const(self.param(f"{p}.cls_token").reshape(1, 1, d))
            groups = self.op("Slice", [self.op("Shape", [x]), self.const(np.array([0], np.int64)),
                                       self.const(np.array([1], np.int64))])
            shape = self.op("Concat", [groups, self.const(np.array([1, d], np.int64))], axis=0)
            x = self.op("Concat", [self.op("Expand", [token, shape]), x], axis=1)
            tokens += 1
        if pos == "learned":
            x = self.op("Add", [x, self.const(self.param(f"{p}.pos_embedding"))])
        elif pos == "sinusoidal":
            x = self.op("Add", [x, self.const(sinusoidal(tokens, d))])
        elif pos != "none":
            raise SystemExit(f"pos_encoding {pos!r} is not known here")
        return x, tokens

    def pool(self, x, pool, cls, tokens):
        if pool == "mean":
            if cls:
                x = self.op("Slice", [x, self.const(np.array([1], np.int64)),
                                      self.const(np.array([tokens], np.int64)),
                                      self.const(np.array([1], np.int64))])
            return self.op("ReduceMean", [x], axes=[1], keepdims=0)
        if pool in ("cls", "last"):
            at = 0 if pool == "cls" else tokens - 1
            return self.op("Gather", [x, self.const(np.array(at, np.int64))], axis=1)
        if pool == "none":
            return None
        raise SystemExit(f"pool {pool!r} is not known here")


def sinusoidal(tokens, d):
    """docs/FORMAT.md's table, computed in f32 as the engine does."""
    p = np.arange(tokens, dtype=np.float32)[:, None]
    i2 = (np.arange(d) - np.arange(d) % 2).astype(np.float32)
    angle = p * np.exp(-(i2 / np.float32(d)) * np.float32(math.log(10000.0)))
    return np.where(np.arange(d) % 2 == 0, np.sin(angle), np.cos(angle)).astype(np.float32)


def nonvisual(g, s, frames, x, prefix):
    p = f"{prefix}streams.{s['name']}"
    d, steps, f = s["d_model"], C.steps(s, frames), C.feature_width(s)
    if s["tokenizer"] == "linear":
        t, tokens = g.linear(x, f"{p}.embed"), steps
    elif s["tokenizer"] == "ft":
        xt = g.op("Unsqueeze", [x, g.const(np.array([-1], np.int64))])
        t = g.op("Add", [g.op("Mul", [xt, g.const(g.param(f"{p}.embed.weight"))]),
                         g.const(g.param(f"{p}.embed.bias"))])
        t = g.op("Reshape", [t, g.const(np.array([0, -1, d], np.int64))])
        tokens = steps * f
    else:
        raise SystemExit(f"tokenizer {s['tokenizer']!r} is not known here")
    cls = s["cls"] or s["tokenizer"] == "ft"
    t, tokens = g.cls_and_positions(t, cls, s["pos_encoding"], p, tokens, d)
    out = g.encoder(t, p, d, s["heads"], s["layers"], s["mlp"], tokens, s["causal"])
    return g.pool(out, s["pool"], cls, tokens), out, tokens, d


def vivit(g, s, frames, x, prefix):
    p = f"{prefix}streams.{s['name']}"
    d, (kt, kh, kw) = s["d_model"], s["tubelet"]
    nt, nh, nw = frames // kt, s["image_size"][0] // kh, s["image_size"][1] // kw
    c = g.op("Transpose", [x], perm=[0, 4, 1, 2, 3])
    e = g.op("Conv", [c, g.const(g.param(f"{p}.embed.weight")), g.const(g.param(f"{p}.embed.bias"))],
             kernel_shape=[kt, kh, kw], strides=[kt, kh, kw])
    cls, pos, mlp = s["cls"], s["pos_encoding"], s["mlp"]
    if s["arch"] == "spatiotemporal":
        t = g.op("Transpose", [g.op("Reshape", [e, g.const(np.array([0, d, -1], np.int64))])],
                 perm=[0, 2, 1])
        t, tokens = g.cls_and_positions(t, cls, pos, p, nt * nh * nw, d)
        out = g.encoder(t, p, d, s["heads"], s["layers"], mlp, tokens)
    elif s["arch"] == "factorised":
        sp = f"{p}.spatial"
        t = g.op("Transpose", [e], perm=[0, 2, 3, 4, 1])
        t = g.op("Reshape", [t, g.const(np.array([-1, nh * nw, d], np.int64))])
        t, tokens = g.cls_and_positions(t, cls, pos, sp, nh * nw, d)
        spatial = g.encoder(t, sp, d, s["heads"], s["layers"], mlp, tokens)
        vecs = g.pool(spatial, "cls" if cls else "mean", cls, tokens)
        tp = f"{p}.temporal"
        t = g.op("Reshape", [vecs, g.const(np.array([-1, nt, d], np.int64))])
        t, tokens = g.cls_and_positions(t, cls, pos, tp, nt, d)
        out = g.encoder(t, tp, d, s["heads"], s["temporal_layers"], mlp, tokens)
    else:
        raise SystemExit(f"arch {s['arch']!r} is not known here")
    return g.pool(out, s["pool"], cls, tokens), out, tokens, d


def fuse(g, fusion, outs, prefix):
    kind = fusion["kind"]
    if kind in ("gap", "concat_ffn"):
        x = outs[0][0] if len(outs) == 1 else g.op("Concat", [o[0] for o in outs], axis=1)
        for j, _ in enumerate(fusion.get("hidden", [])):
            x = g.gelu(g.linear(x, f"{prefix}fusion.mlp.{j}"))
        return x
    if kind not in ("transformer", "lstm"):
        raise SystemExit(f"fusion {kind!r} is not known here")
    width = fusion["d_model"] if kind == "transformer" else fusion["proj_dim"]
    parts = [g.linear(tok, f"{prefix}fusion.proj.{name}") for _, tok, _, _, name in outs]
    joint = parts[0] if len(parts) == 1 else g.op("Concat", parts, axis=1)
    tokens = sum(o[2] for o in outs)
    if kind == "transformer":
        joint = g.op("Add", [joint, g.const(sinusoidal(tokens, width))])
        enc = g.encoder(joint, f"{prefix}fusion", width, fusion["heads"], fusion["layers"],
                        "standard", tokens)
        return g.op("ReduceMean", [enc], axes=[1], keepdims=0)
    return lstm(g, joint, fusion["hidden_size"], f"{prefix}fusion.lstm")


def lstm(g, x, h, p):
    """PyTorch's gates i, f, g, o as ONNX's i, o, f, c; one bias, zero state."""
    order = [0, 3, 1, 2]

    def gates(a):
        return np.concatenate([a[k * h:(k + 1) * h] for k in order])[None]

    w, r, b = g.param(f"{p}.weight_ih"), g.param(f"{p}.weight_hh"), g.param(f"{p}.bias")
    bias = np.concatenate([gates(b)[0], np.zeros(4 * h, np.float32)])[None]
    seq = g.op("Transpose", [x], perm=[1, 0, 2])
    _, y_h = g.op("LSTM", [seq, g.const(gates(w)), g.const(gates(r)), g.const(bias)], outputs=2,
                  hidden_size=h)
    return g.op("Squeeze", [y_h, g.const(np.array([0], np.int64))])


def model_logit(g, m, prefix, inputs):
    outs = []
    for s in m["streams"]:
        build = nonvisual if s["kind"] == "nonvisual" else vivit
        pooled, tokens, n, d = build(g, s, m["frames"], inputs[s["name"]], prefix)
        outs.append((pooled, tokens, n, d, s["name"]))
    x = fuse(g, m["fusion"], outs, prefix)
    return g.linear(x, f"{prefix}head")


def export(path, out):
    cfg, tensors = read_vitped(path)
    members = C.members(cfg)
    g = Graph(tensors, cfg.get("norm_eps", members[0]["norm_eps"]),
              cfg.get("gelu", members[0]["gelu"]))
    inputs, shapes = {}, {}
    for m in members:
        for s in m["streams"]:
            shapes[s["name"]] = C.input_shape(s, m["frames"])
            inputs[s["name"]] = s["name"]
    if "ensemble" in cfg:
        ps = [g.op("Sigmoid", [model_logit(g, m, f"members.{i}.", inputs)])
              for i, m in enumerate(members)]
        joined = g.op("Concat", ps, axis=1)
        logit = g.linear(joined, "ensemble.combine")
    else:
        logit = model_logit(g, cfg, "", inputs)
    prob = g.op("Sigmoid", [logit])
    g.nodes.append(helper.make_node("Reshape", [prob, g.const(np.array([-1], np.int64))],
                                    ["probability"]))
    unused = sorted(set(tensors) - g.used)
    if unused:
        raise SystemExit(f"{path}: tensors the exporter did not use: {unused[:5]}")
    graph = helper.make_graph(
        g.nodes, cfg.get("name", "vitped"),
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["B", *shapes[n]]) for n in inputs],
        [helper.make_tensor_value_info("probability", TensorProto.FLOAT, ["B"])],
        initializer=g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="vitped tools/onnx_export.py")
    onnx.checker.check_model(model)
    onnx.save(model, out)
    return sorted(shapes.items())


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    print(export(sys.argv[1], sys.argv[2]))
