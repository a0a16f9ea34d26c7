"""Import models built like the Keras ViViT example (keras-io,
examples/vision/vivit.py) into a vitped-1 spatiotemporal stream.

That example's model is: a Conv3D tubelet embedding (kernel = stride, valid
padding) flattened to tokens; an Embedding of learned positions added to
them; pre-norm blocks of LayerNormalization, MultiHeadAttention, a residual,
LayerNormalization, a two-Dense MLP with GELU after both Dense layers, a
residual; a final LayerNormalization; global average pooling; a Dense
classifier. `import_model` walks the weight-bearing layers of such a model in
order and maps them onto `arch: spatiotemporal, mlp: gelu_both, pool: mean`.

It needs the model object (build it with your code, then `load_weights`, or
`keras.saving.load_model` with your custom objects). It refuses what vitped-1
cannot express, with the reason: inputs that are not RGB, tubelet sizes that
do not divide the input, a classifier other than 1 sigmoid unit or 2 softmax
units, MLP activations that are not GELU, LayerNorms of unequal epsilon.
"""

import numpy as np
import keras
from keras import layers

from .export import layer_tensors
from .layers import PACKAGE

LEAVES = (layers.Conv3D, layers.Embedding, layers.LayerNormalization,
          layers.MultiHeadAttention, layers.Dense)


class UnsupportedModel(ValueError):
    pass


def _leaves(layer):
    if isinstance(layer, LEAVES):
        return [layer]
    found = []
    subs = layer.layers if hasattr(layer, "layers") else layer._flatten_layers(
        include_self=False, recursive=False)
    for sub in subs:
        found += _leaves(sub)
    return found


def _gelu_kind(fn, where):
    x = np.linspace(-4, 4, 81).astype(np.float32)
    y = np.asarray(keras.ops.convert_to_numpy(fn(keras.ops.convert_to_tensor(x))))
    for kind, approx in (("erf", False), ("tanh", True)):
        ref = np.asarray(keras.ops.convert_to_numpy(
            keras.activations.gelu(keras.ops.convert_to_tensor(x), approximate=approx)))
        if np.max(np.abs(y - ref)) < 1e-6:
            return kind
    raise UnsupportedModel(f"{where}: the MLP activation is not GELU (erf or tanh); vitped-1 cannot express it")


def _take(leaves, kind, what):
    if not leaves or not isinstance(leaves[0], kind):
        got = type(leaves[0]).__name__ if leaves else "the end of the model"
        raise UnsupportedModel(f"expected {what} ({kind.__name__}), found {got}")
    return leaves.pop(0)


def import_model(model, name="local_context", input_kind="local_context"):
    """(config dict, {tensor name: array}) of a Keras-ViViT-example model."""
    shape = model.inputs[0].shape  # (None, T, H, W, C)
    if len(shape) != 5 or shape[-1] != 3:
        raise UnsupportedModel(f"input shape {tuple(shape)}: vitped-1 ViViT streams take [B, T, H, W, 3] RGB frames")
    frames, h, w = int(shape[1]), int(shape[2]), int(shape[3])
    leaves = _leaves(model)
    conv = _take(leaves, layers.Conv3D, "the tubelet embedding")
    tub = tuple(conv.kernel_size)
    if tuple(conv.strides) != tub or conv.padding != "valid":
        raise UnsupportedModel(f"Conv3D {conv.name}: kernel {tub}, strides {tuple(conv.strides)}, padding {conv.padding}: a tubelet needs kernel = stride and valid padding")
    if frames % tub[0] or h % tub[1] or w % tub[2]:
        raise UnsupportedModel(f"tubelet {tub} does not divide the input {frames}x{h}x{w}")
    d = conv.filters
    p = f"streams.{name}"
    t = {f"{p}.embed.{k}": v for k, v in layer_tensors(conv).items()}
    emb = _take(leaves, layers.Embedding, "the learned positions")
    t[f"{p}.pos_embedding"] = np.asarray(keras.ops.convert_to_numpy(emb.embeddings), np.float32)
    eps, gelu, heads, mlp_dim, i = None, None, None, None, 0
    while len(leaves) > 2:
        b = f"{p}.blocks.{i}"
        n1 = _take(leaves, layers.LayerNormalization, f"block {i}'s first LayerNorm")
        att = _take(leaves, layers.MultiHeadAttention, f"block {i}'s attention")
        n2 = _take(leaves, layers.LayerNormalization, f"block {i}'s second LayerNorm")
        fc1 = _take(leaves, layers.Dense, f"block {i}'s first MLP Dense")
        fc2 = _take(leaves, layers.Dense, f"block {i}'s second MLP Dense")
        if att._key_dim * att._num_heads != d:
            raise UnsupportedModel(f"{att.name}: heads x key_dim = {att._num_heads}x{att._key_dim} is not d_model {d}")
        heads, mlp_dim = att._num_heads, fc1.units
        for n in (n1, n2):
            eps = n.epsilon if eps is None else eps
            if n.epsilon != eps:
                raise UnsupportedModel(f"{n.name}: epsilon {n.epsilon} differs from {eps}; vitped-1 has one norm_eps")
        for fc in (fc1, fc2):
            kind = _gelu_kind(fc.activation, fc.name)
            if gelu not in (None, kind):
                raise UnsupportedModel(f"{fc.name}: GELU {kind} after GELU {gelu} elsewhere; vitped-1 has one gelu")
            gelu = kind
        for short, layer in (("norm1", n1), ("attn", att), ("norm2", n2),
                             ("mlp.fc1", fc1), ("mlp.fc2", fc2)):
            for k, v in layer_tensors(layer).items():
                t[f"{b}.{short}.{k}"] = v
        i += 1
    norm = _take(leaves, layers.LayerNormalization, "the final LayerNorm")
    if eps is not None and norm.epsilon != eps:
        raise UnsupportedModel(f"{norm.name}: epsilon {norm.epsilon} differs from the blocks' {eps}")
    t.update({f"{p}.norm.{k}": v for k, v in layer_tensors(norm).items()})
    head = _take(leaves, layers.Dense, "the classifier")
    wk = np.asarray(keras.ops.convert_to_numpy(head.kernel), np.float32)
    bk = np.asarray(keras.ops.convert_to_numpy(head.bias), np.float32)
    act = getattr(head.activation, "__name__", str(head.activation))
    if head.units == 1 and act == "sigmoid":
        w1, b1 = wk[:, 0], bk[0]
    elif head.units == 2 and act == "softmax":
        # softmax over 2 classes is sigmoid(z1 - z0): P(class 1) = crossing.
        w1, b1 = wk[:, 1] - wk[:, 0], bk[1] - bk[0]
    else:
        raise UnsupportedModel(f"classifier {head.name}: {head.units} units with {act}; vitped-1 has one crossing probability (1 sigmoid unit or 2 softmax units)")
    t["head.weight"] = w1[None, :].astype(np.float32)
    t["head.bias"] = np.array([b1], np.float32)
    cfg = {
        "format": "vitped-1", "name": f"imported from Keras ViViT example model {model.name}",
        "frames": frames, "norm_eps": float(eps if eps is not None else norm.epsilon),
        "gelu": gelu or "erf",
        "streams": [{"kind": "vivit", "name": name, "input": input_kind, "image_size": [h, w],
                     "tubelet": list(tub), "arch": "spatiotemporal", "d_model": d,
                     "heads": heads or 1, "mlp_dim": mlp_dim or d, "layers": i,
                     "pos_encoding": "learned", "cls": False, "mlp": "gelu_both", "pool": "mean"}],
        "fusion": {"kind": "gap"},
    }
    return cfg, t


# --- A model shaped like the example, for the golden fixtures and the docs ---

@keras.saving.register_keras_serializable(PACKAGE)
class TubeletEmbedding(layers.Layer):
    def __init__(self, embed_dim, patch_size, **kwargs):
        super().__init__(**kwargs)
        self.embed_dim, self.patch_size = embed_dim, tuple(patch_size)
        self.projection = layers.Conv3D(embed_dim, self.patch_size, strides=self.patch_size,
                                        padding="VALID")
        self.flatten = layers.Reshape((-1, embed_dim))

    def call(self, videos):
        return self.flatten(self.projection(videos))


@keras.saving.register_keras_serializable(PACKAGE)
class PositionalEncoder(layers.Layer):
    def __init__(self, embed_dim, **kwargs):
        super().__init__(**kwargs)
        self.embed_dim = embed_dim

    def build(self, input_shape):
        self.position_embedding = layers.Embedding(input_shape[1], self.embed_dim)
        self.position_embedding.build((input_shape[1],))
        self.n = input_shape[1]

    def call(self, tokens):
        return tokens + self.position_embedding(keras.ops.arange(self.n))


def example_model(input_shape=(8, 32, 32, 3), patch_size=(2, 8, 8), embed_dim=16,
                  num_heads=2, transformer_layers=2, num_classes=2, eps=1e-6):
    """A classifier with the example's structure (ops.gelu, i.e. tanh GELU, as in its Keras 3 version)."""
    inputs = layers.Input(shape=input_shape)
    x = PositionalEncoder(embed_dim)(TubeletEmbedding(embed_dim, patch_size)(inputs))
    for _ in range(transformer_layers):
        x1 = layers.LayerNormalization(epsilon=eps)(x)
        a = layers.MultiHeadAttention(num_heads=num_heads, key_dim=embed_dim // num_heads,
                                      dropout=0.1)(x1, x1)
        x2 = layers.Add()([a, x])
        x3 = layers.LayerNormalization(epsilon=eps)(x2)
        x3 = keras.Sequential([layers.Dense(embed_dim * 4, activation=keras.ops.gelu),
                               layers.Dense(embed_dim, activation=keras.ops.gelu)])(x3)
        x = layers.Add()([x3, x2])
    x = layers.LayerNormalization(epsilon=eps)(x)
    x = layers.GlobalAvgPool1D()(x)
    act = "sigmoid" if num_classes == 1 else "softmax"
    return keras.Model(inputs, layers.Dense(num_classes, activation=act)(x))
