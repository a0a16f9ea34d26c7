"""Builds a Keras model from any vitped-1 config, out of Keras's own layers
(Dense, MultiHeadAttention, LayerNormalization, Conv3D, LSTM) wherever one
exists. Every weight-bearing layer is named after the vitped tensor prefix it
exports to, so `export.export` needs nothing but the model."""

import keras
from keras import layers

from . import config as C
from .layers import (ClsToken, FeatureTokenizer, LearnedPositions, Pool, Regroup,
                     SinusoidalPositions, gelu)


class _Ctx:
    def __init__(self, cfg, prefix, dropout):
        self.eps = cfg["norm_eps"]
        self.act = gelu(cfg["gelu"])
        self.prefix = prefix
        self.dropout = dropout
        self.taps = {}

    def name(self, n):
        return self.prefix + n


def _dense(ctx, units, name, activation=None):
    return layers.Dense(units, activation=activation, name=ctx.name(name))


def _encoder(ctx, x, p, heads, mlp_dim, n_layers, mlp="standard", causal=False):
    d = x.shape[-1]
    for i in range(n_layers):
        b = f"{p}.blocks.{i}"
        h = layers.LayerNormalization(epsilon=ctx.eps, name=ctx.name(f"{b}.norm1"))(x)
        a = layers.MultiHeadAttention(heads, d // heads, dropout=ctx.dropout,
                                      name=ctx.name(f"{b}.attn"))(h, h, use_causal_mask=causal)
        x = x + layers.Dropout(ctx.dropout)(a)
        h = layers.LayerNormalization(epsilon=ctx.eps, name=ctx.name(f"{b}.norm2"))(x)
        h = _dense(ctx, mlp_dim, f"{b}.mlp.fc1", ctx.act)(h)
        h = _dense(ctx, d, f"{b}.mlp.fc2", ctx.act if mlp == "gelu_both" else None)(h)
        x = x + layers.Dropout(ctx.dropout)(h)
    return layers.LayerNormalization(epsilon=ctx.eps, name=ctx.name(f"{p}.norm"))(x)


def _cls_and_positions(ctx, x, p, cls, pos):
    if cls:
        x = ClsToken(name=ctx.name(f"{p}.cls_token"))(x)
    if pos == "learned":
        x = LearnedPositions(name=ctx.name(f"{p}.pos_embedding"))(x)
    elif pos == "sinusoidal":
        x = SinusoidalPositions()(x)
    return x


def _pool(x, mode, cls):
    return None if mode == "none" else Pool(mode, skip_first=cls and mode == "mean")(x)


def _nonvisual(ctx, s, x):
    p = f"streams.{s['name']}"
    if s["tokenizer"] == "ft":
        t = FeatureTokenizer(s["d_model"], name=ctx.name(f"{p}.embed"))(x)
    else:
        t = _dense(ctx, s["d_model"], f"{p}.embed")(x)
    t = _cls_and_positions(ctx, t, p, s["cls"], s["pos_encoding"])
    t = _encoder(ctx, t, p, s["heads"], s["mlp_dim"], s["layers"], s["mlp"], s["causal"])
    ctx.taps[f"{p}.tokens"] = t
    return t, _pool(t, s["pool"], s["cls"])


def _vivit(ctx, s, x, frames):
    p = f"streams.{s['name']}"
    kt, kh, kw = s["tubelet"]
    h, w = s["image_size"]
    nt, nh, nw = frames // kt, h // kh, w // kw
    d = s["d_model"]
    t = layers.Conv3D(d, (kt, kh, kw), strides=(kt, kh, kw), padding="valid",
                      name=ctx.name(f"{p}.embed"))(x)
    enc = dict(heads=s["heads"], mlp_dim=s["mlp_dim"], mlp=s["mlp"])
    if s["arch"] == "spatiotemporal":
        t = layers.Reshape((nt * nh * nw, d))(t)
        t = _cls_and_positions(ctx, t, p, s["cls"], s["pos_encoding"])
        t = _encoder(ctx, t, p, n_layers=s["layers"], **enc)
    else:
        sp, tp = f"{p}.spatial", f"{p}.temporal"
        t = Regroup((nh * nw, d))(t)  # [B·nt, nh·nw, d]
        t = _cls_and_positions(ctx, t, sp, s["cls"], s["pos_encoding"])
        t = _encoder(ctx, t, sp, n_layers=s["layers"], **enc)
        f = Pool("cls")(t) if s["cls"] else Pool("mean")(t)
        f = Regroup((nt, d))(f)
        ctx.taps[f"{sp}.frames"] = f
        t = _cls_and_positions(ctx, f, tp, s["cls"], s["pos_encoding"])
        t = _encoder(ctx, t, tp, n_layers=s["temporal_layers"], **enc)
    ctx.taps[f"{p}.tokens"] = t
    return t, _pool(t, s["pool"], s["cls"])


def _fusion(ctx, fusion, streams, outs):
    kind = fusion["kind"]
    need = {"gap": "mean", "transformer": "none", "lstm": "none"}.get(kind)
    for s in streams:
        if need and s["pool"] != need or kind == "concat_ffn" and s["pool"] == "none":
            raise ValueError(f"stream `{s['name']}` has pool {s['pool']}, which fusion {kind} cannot take")
    if kind in ("concat_ffn", "gap"):
        pooled = [o[1] for o in outs]
        x = pooled[0] if len(pooled) == 1 else layers.Concatenate()(pooled)
        for j, hdim in enumerate(fusion.get("hidden", []) if kind == "concat_ffn" else []):
            x = _dense(ctx, hdim, f"fusion.mlp.{j}", ctx.act)(x)
        return x
    width = fusion["d_model"] if kind == "transformer" else fusion["proj_dim"]
    toks = [_dense(ctx, width, f"fusion.proj.{s['name']}")(o[0]) for s, o in zip(streams, outs)]
    x = toks[0] if len(toks) == 1 else layers.Concatenate(axis=1)(toks)
    if kind == "transformer":
        x = SinusoidalPositions()(x)
        x = _encoder(ctx, x, "fusion", fusion["heads"], fusion["mlp_dim"], fusion["layers"])
        return Pool("mean")(x)
    return layers.LSTM(fusion["hidden_size"], name=ctx.name("fusion.lstm"))(x)


def _member(cfg, inputs, prefix, dropout):
    ctx = _Ctx(cfg, prefix, dropout)
    outs = []
    for s in cfg["streams"]:
        x = inputs[s["name"]]
        outs.append(_nonvisual(ctx, s, x) if s["kind"] == "nonvisual"
                    else _vivit(ctx, s, x, cfg["frames"]))
    x = _fusion(ctx, cfg["fusion"], cfg["streams"], outs)
    ctx.taps["fusion.out"] = x
    if dropout:
        x = layers.Dropout(dropout)(x)
    logit = _dense(ctx, 1, "head")(x)
    ctx.taps["logit"] = logit
    return logit, {prefix + k: v for k, v in ctx.taps.items()}


def build(cfg, taps=False, dropout=0.0):
    """The Keras model of `cfg` (a dict, defaults filled by `config.complete`).

    Inputs are keyed by stream name, shapes as MODEL.md section 2. The output is
    the probability [B, 1]; with `taps`, a dict that also holds the engine's
    intermediate values under the engine's tap names. `dropout` is for training
    only: it has no weights and no effect at inference.
    """
    cfg = C.complete(cfg)
    inputs = {}
    for m in C.members(cfg):
        for s in m["streams"]:
            frames = m["frames"]
            if s["name"] not in inputs:
                inputs[s["name"]] = keras.Input(C.input_shape(s, frames), name=s["name"])
    all_taps = {}
    if "ensemble" in cfg:
        probs = []
        for i, m in enumerate(cfg["ensemble"]):
            logit, t = _member(m, inputs, f"members.{i}.", dropout)
            all_taps.update(t)
            probs.append(layers.Activation("sigmoid")(logit))
        p = layers.Concatenate()(probs) if len(probs) > 1 else probs[0]
        logit = layers.Dense(1, name="ensemble.combine")(p)
        all_taps["logit"] = logit
    else:
        logit, all_taps = _member(cfg, inputs, "", dropout)
    prob = layers.Activation("sigmoid", name="probability")(logit)
    outputs = {"probability": prob, **all_taps} if taps else prob
    return keras.Model(inputs=inputs, outputs=outputs, name="vitped")

