"""vitped-1 file -> the weights of a Keras model from `build.build`: the
inverse of `export`, so a shipped file can be fine-tuned or checked in Keras."""

import keras
import numpy as np
from safetensors.numpy import load_file

from .layers import ClsToken, FeatureTokenizer, LearnedPositions


def _set(var, value, name):
    value = np.asarray(value, np.float32)
    if tuple(var.shape) != value.shape:
        raise ValueError(f"{name}: file has {value.shape}, the Keras model needs {tuple(var.shape)}")
    var.assign(value)


def load_weights(model, path):
    """Assigns every tensor of `path` to `model`; a tensor left over or missing is an error."""
    t = {k: v.astype(np.float32) for k, v in load_file(path).items()}
    used = set()

    def take(name):
        if name not in t:
            raise ValueError(f"{path}: missing tensor {name}")
        used.add(name)
        return t[name]

    L = keras.layers
    for layer in model.layers:
        p = layer.name
        if isinstance(layer, L.MultiHeadAttention):
            for short, dense in (("q", layer._query_dense), ("k", layer._key_dense),
                                 ("v", layer._value_dense)):
                _set(dense.kernel, take(f"{p}.{short}.weight").T.reshape(dense.kernel.shape), p)
                _set(dense.bias, take(f"{p}.{short}.bias").reshape(dense.bias.shape), p)
            o = layer._output_dense
            _set(o.kernel, take(f"{p}.o.weight").T.reshape(o.kernel.shape), p)
            _set(o.bias, take(f"{p}.o.bias"), p)
        elif isinstance(layer, L.Dense):
            _set(layer.kernel, take(f"{p}.weight").T, p)
            _set(layer.bias, take(f"{p}.bias"), p)
        elif isinstance(layer, L.LayerNormalization):
            _set(layer.gamma, take(f"{p}.weight"), p)
            _set(layer.beta, take(f"{p}.bias"), p)
        elif isinstance(layer, L.Conv3D):
            _set(layer.kernel, take(f"{p}.weight").transpose(2, 3, 4, 1, 0), p)
            _set(layer.bias, take(f"{p}.bias"), p)
        elif isinstance(layer, L.LSTM):
            c = layer.cell
            _set(c.kernel, take(f"{p}.weight_ih").T, p)
            _set(c.recurrent_kernel, take(f"{p}.weight_hh").T, p)
            _set(c.bias, take(f"{p}.bias"), p)
        elif isinstance(layer, FeatureTokenizer):
            _set(layer.w, take(f"{p}.weight"), p)
            _set(layer.b, take(f"{p}.bias"), p)
        elif isinstance(layer, ClsToken):
            _set(layer.token, take(p), p)
        elif isinstance(layer, LearnedPositions):
            _set(layer.table, take(p), p)
    left = sorted(set(t) - used)
    if left:
        raise ValueError(f"{path}: tensors the Keras model has no place for: {', '.join(left[:5])}")
