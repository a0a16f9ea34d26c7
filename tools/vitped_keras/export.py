"""Keras model -> vitped-1 file, converting every weight to the spec's
PyTorch layout. Works on models from `build.build` (or any model whose
weight-bearing layers are named after vitped tensor prefixes)."""

import json

import keras
import numpy as np
from safetensors.numpy import save_file

from .layers import ClsToken, FeatureTokenizer, LearnedPositions


def _np(v):
    return np.asarray(keras.ops.convert_to_numpy(v), dtype=np.float32)


def _mha(layer):
    out = {}
    for short, dense in (("q", layer._query_dense), ("k", layer._key_dense),
                         ("v", layer._value_dense)):
        k = _np(dense.kernel)  # [d, heads, dh]
        out[f"{short}.weight"] = k.reshape(k.shape[0], -1).T
        out[f"{short}.bias"] = _np(dense.bias).reshape(-1)
    k = _np(layer._output_dense.kernel)  # [heads, dh, d]
    out["o.weight"] = k.reshape(-1, k.shape[-1]).T
    out["o.bias"] = _np(layer._output_dense.bias)
    return out


def layer_tensors(layer):
    """{suffix: array} in vitped layout for one named layer, or None if it holds no weights."""
    L = keras.layers
    if isinstance(layer, L.MultiHeadAttention):
        return _mha(layer)
    if isinstance(layer, L.Dense):
        return {"weight": _np(layer.kernel).T, "bias": _np(layer.bias)}
    if isinstance(layer, L.LayerNormalization):
        return {"weight": _np(layer.gamma), "bias": _np(layer.beta)}
    if isinstance(layer, L.Conv3D):
        return {"weight": _np(layer.kernel).transpose(4, 3, 0, 1, 2), "bias": _np(layer.bias)}
    if isinstance(layer, L.LSTM):
        # Keras gate order i, f, c, o is PyTorch's i, f, g, o.
        c = layer.cell
        return {"weight_ih": _np(c.kernel).T, "weight_hh": _np(c.recurrent_kernel).T,
                "bias": _np(c.bias)}
    if isinstance(layer, FeatureTokenizer):
        return {"weight": _np(layer.w), "bias": _np(layer.b)}
    if isinstance(layer, ClsToken):
        return {"": _np(layer.token)}
    if isinstance(layer, LearnedPositions):
        return {"": _np(layer.table)}
    return None


def tensors(model):
    out = {}
    for layer in model.layers:
        t = layer_tensors(layer)
        if t is None:
            continue
        for suffix, arr in t.items():
            name = f"{layer.name}.{suffix}" if suffix else layer.name
            out[name] = np.ascontiguousarray(arr)
    return out


def save(path, tensor_map, cfg, dtype="f32", extra_metadata=None):
    """Writes tensors + config as a vitped-1 file (`dtype` f32 or f16)."""
    cast = np.float16 if dtype == "f16" else np.float32
    body = {k: np.ascontiguousarray(v.astype(cast)) for k, v in tensor_map.items()}
    meta = {"vitped.config": json.dumps(cfg)}
    meta.update(extra_metadata or {})
    save_file(body, path, metadata=meta)


def export(model, cfg, path, dtype="f32", extra_metadata=None):
    """Exports `model` (built from `cfg`) to `path`."""
    save(path, tensors(model), cfg, dtype, extra_metadata)
