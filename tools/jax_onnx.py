"""Plain JAX, no Keras: the standard-op ONNX graph tools/onnx_export.py
writes for a vitped-1 file (the graph ONNX Runtime runs in
tools/bench_ort.py) turned into one jax.numpy function and jitted, so XLA
compiles exactly the ops a hand-written JAX model would call: MatMul,
LayerNormalization, Softmax, Erf, Conv, LSTM (a lax.scan), and the shape
ops. Shapes stay static under jit: a node whose inputs are all constants
(Shape, and what is computed from shapes) runs in numpy, once, while
tracing. tools/bench_jax.py times it beside the Keras reference.

    tools/.venv/bin/python tools/jax_onnx.py MODEL.onnx   # runs it once on random inputs
"""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import onnx
from onnx import helper, numpy_helper


def _static(*xs):
    return all(isinstance(x, np.ndarray) for x in xs if x is not None)


def _np(*xs):
    """numpy where every operand is a constant (kept static), else jax.numpy."""
    return np if _static(*xs) else jnp


def _ints(x):
    return [int(v) for v in np.asarray(x).reshape(-1)]


def _reshape(x, shape):
    dims = [x.shape[i] if d == 0 else d for i, d in enumerate(_ints(shape))]
    return _np(x).reshape(x, dims)


def _slice(x, starts, ends, axes=None, steps=None):
    axes = _ints(axes) if axes is not None else list(range(len(_ints(starts))))
    steps = _ints(steps) if steps is not None else [1] * len(axes)
    index = [slice(None)] * x.ndim
    for a, s, e, st in zip(axes, _ints(starts), _ints(ends), steps):
        index[a] = slice(s, min(e, x.shape[a]), st)
    return x[tuple(index)]


def _layer_norm(x, scale, bias, axis=-1, epsilon=1e-5):
    mean = jnp.mean(x, axis=axis, keepdims=True)
    var = jnp.mean(jnp.square(x - mean), axis=axis, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + epsilon) * scale + bias


def _conv(x, w, b=None, kernel_shape=None, strides=None, pads=None, dilations=None, group=1):
    n = x.ndim - 2
    pads = pads or [0] * 2 * n
    spatial = "DHW"[-n:]
    y = jax.lax.conv_general_dilated(
        x, w, window_strides=strides or [1] * n,
        padding=list(zip(pads[:n], pads[n:])), rhs_dilation=dilations,
        dimension_numbers=("NC" + spatial, "OI" + spatial, "NC" + spatial),
        feature_group_count=group)
    return y if b is None else y + b.reshape(1, -1, *[1] * n)


def _lstm(x, w, r, b=None, *_, hidden_size=None, **__):
    """ONNX LSTM, one direction, gates in ONNX order (i, o, f, c); returns (Y, Y_h)."""
    h = hidden_size
    bias = jnp.zeros(8 * h, x.dtype) if b is None else b[0]
    wx, wr, bias = w[0], r[0], bias[:4 * h] + bias[4 * h:]
    state = (jnp.zeros((x.shape[1], h), x.dtype),) * 2

    def step(carry, xt):
        ht, ct = carry
        g = xt @ wx.T + ht @ wr.T + bias
        i, o, f, c = (g[:, k * h:(k + 1) * h] for k in range(4))
        i, o, f = jax.nn.sigmoid(i), jax.nn.sigmoid(o), jax.nn.sigmoid(f)
        ct = f * ct + i * jnp.tanh(c)
        ht = o * jnp.tanh(ct)
        return (ht, ct), ht

    (hn, _), ys = jax.lax.scan(step, state, x)
    return ys[:, None], hn[None]


OPS = {
    "Add": lambda a, b: a + b,
    "Mul": lambda a, b: a * b,
    "Div": lambda a, b: a / b,
    "MatMul": lambda a, b: _np(a, b).matmul(a, b),
    "Erf": lambda x: jax.lax.erf(x),
    "Tanh": lambda x: jnp.tanh(x),
    "Sigmoid": lambda x: jax.nn.sigmoid(x),
    "Softmax": lambda x, axis=-1: jax.nn.softmax(x, axis=axis),
    "LayerNormalization": _layer_norm,
    "ReduceMean": lambda x, axes=None, keepdims=1: jnp.mean(x, axis=tuple(axes), keepdims=bool(keepdims)),
    "Reshape": _reshape,
    "Transpose": lambda x, perm=None: _np(x).transpose(x, perm),
    "Concat": lambda *xs, axis=0: _np(*xs).concatenate(xs, axis=axis),
    "Shape": lambda x: np.array(x.shape, np.int64),
    "Slice": _slice,
    "Gather": lambda x, i, axis=0: _np(x, i).take(x, i, axis=axis),
    "Expand": lambda x, shape: jnp.broadcast_to(x, np.broadcast_shapes(x.shape, tuple(_ints(shape)))),
    "Squeeze": lambda x, axes=None: _np(x).squeeze(x, axis=tuple(_ints(axes))),
    "Unsqueeze": lambda x, axes: _np(x).expand_dims(x, axis=tuple(_ints(axes))),
    "Conv": _conv,
    "LSTM": _lstm,
}


def jax_function(onnx_path):
    """The graph as a jitted function of its inputs (a dict by name) → its first output."""
    graph = onnx.load(onnx_path).graph
    consts = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
    unknown = sorted({n.op_type for n in graph.node} - OPS.keys())
    if unknown:
        raise SystemExit(f"{onnx_path}: no plain-JAX op for {', '.join(unknown)}")
    nodes = [(n.op_type, list(n.input), list(n.output),
              {a.name: helper.get_attribute_value(a) for a in n.attribute}) for n in graph.node]
    output = graph.output[0].name

    def run(inputs):
        env = dict(consts)
        env.update(inputs)
        for kind, ins, outs, attrs in nodes:
            got = OPS[kind](*[env[i] if i else None for i in ins], **attrs)
            for name, value in zip(outs, got if len(outs) > 1 else [got]):
                env[name] = value
        return env[output]

    return jax.jit(run)


def main():
    fn = jax_function(sys.argv[1])
    graph = onnx.load(sys.argv[1]).graph
    rng = np.random.default_rng(0)
    x = {}
    for i in graph.input:
        dims = [d.dim_value or 2 for d in i.type.tensor_type.shape.dim]
        x[i.name] = rng.random(dims, np.float32)
    print(np.asarray(fn(x)))


if __name__ == "__main__":
    main()
