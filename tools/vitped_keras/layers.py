"""The few pieces of the family that Keras has no layer for. Each holds its
weights under the vitped tensor name it exports to (its layer name)."""

import math

import keras
import numpy as np
from keras import ops

PACKAGE = "vitped"


@keras.saving.register_keras_serializable(PACKAGE)
def gelu_tanh(x):
    return keras.activations.gelu(x, approximate=True)


def gelu(kind):
    """The activation for the config's `gelu`: erf is Keras's own `"gelu"`."""
    return "gelu" if kind == "erf" else gelu_tanh


def sinusoid_table(n, d):
    pos = np.arange(n, dtype=np.float64)[:, None]
    i = np.arange(0, d, 2, dtype=np.float64)
    angle = pos / np.power(10000.0, i / d)
    table = np.zeros((n, d), np.float64)
    table[:, 0::2] = np.sin(angle)
    table[:, 1::2] = np.cos(angle)[:, : d // 2]
    return table.astype(np.float32)


@keras.saving.register_keras_serializable(PACKAGE)
class ClsToken(keras.layers.Layer):
    """Prepends one learned token: [B, N, d] -> [B, N+1, d]."""

    def build(self, input_shape):
        self.token = self.add_weight(
            shape=(input_shape[-1],), initializer=keras.initializers.TruncatedNormal(stddev=0.02),
            name="token")

    def call(self, x):
        b = ops.shape(x)[0]
        t = ops.broadcast_to(ops.reshape(self.token, (1, 1, -1)), (b, 1, ops.shape(x)[-1]))
        return ops.concatenate([ops.cast(t, x.dtype), x], axis=1)


@keras.saving.register_keras_serializable(PACKAGE)
class LearnedPositions(keras.layers.Layer):
    """Adds a learned [N, d] table."""

    def build(self, input_shape):
        self.table = self.add_weight(
            shape=(input_shape[1], input_shape[2]),
            initializer=keras.initializers.TruncatedNormal(stddev=0.02), name="table")

    def call(self, x):
        return x + self.table


@keras.saving.register_keras_serializable(PACKAGE)
class SinusoidalPositions(keras.layers.Layer):
    """Adds MODEL.md's sinusoidal table (no weights)."""

    def call(self, x):
        n, d = x.shape[1], x.shape[2]
        return x + ops.convert_to_tensor(sinusoid_table(n, d))


@keras.saving.register_keras_serializable(PACKAGE)
class FeatureTokenizer(keras.layers.Layer):
    """FT-Transformer tokenizer: [B, S, F] -> [B, S·F, d], token t·F+f = x[t,f]·W[f] + B[f]."""

    def __init__(self, d_model, **kwargs):
        super().__init__(**kwargs)
        self.d_model = d_model

    def build(self, input_shape):
        f = input_shape[-1]
        bound = 1.0 / math.sqrt(self.d_model)
        init = keras.initializers.RandomUniform(-bound, bound)
        self.w = self.add_weight(shape=(f, self.d_model), initializer=init, name="weight")
        self.b = self.add_weight(shape=(f, self.d_model), initializer=init, name="bias")

    def call(self, x):
        y = x[..., None] * self.w + self.b
        return ops.reshape(y, (-1, x.shape[1] * x.shape[2], self.d_model))

    def get_config(self):
        return {**super().get_config(), "d_model": self.d_model}


@keras.saving.register_keras_serializable(PACKAGE)
class Pool(keras.layers.Layer):
    """mean (optionally skipping the CLS at token 0), cls (token 0) or last."""

    def __init__(self, mode, skip_first=False, **kwargs):
        super().__init__(**kwargs)
        self.mode, self.skip_first = mode, skip_first

    def call(self, x):
        if self.mode == "mean":
            return ops.mean(x[:, 1:] if self.skip_first else x, axis=1)
        return x[:, 0] if self.mode == "cls" else x[:, -1]

    def get_config(self):
        return {**super().get_config(), "mode": self.mode, "skip_first": self.skip_first}


@keras.saving.register_keras_serializable(PACKAGE)
class Regroup(keras.layers.Layer):
    """Reshapes to (-1, *shape): folds frames into the batch and back (factorised ViViT)."""

    def __init__(self, shape, **kwargs):
        super().__init__(**kwargs)
        self.target = tuple(shape)

    def call(self, x):
        return ops.reshape(x, (-1, *self.target))

    def compute_output_shape(self, input_shape):
        return (None, *self.target)

    def get_config(self):
        return {**super().get_config(), "shape": list(self.target)}
