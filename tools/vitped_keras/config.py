"""The vitped-1 config with MODEL.md's defaults filled in, as plain dicts."""

import json

FEATURE_WIDTH = {"bbox": 4, "center": 2, "pose": 36, "ped_crossing": 1, "ped_sign": 1,
                 "stop_sign": 1, "traffic_light": 2, "road_type": 3, "orientation": 4,
                 "carrying": 6}

NONVISUAL_DEFAULTS = {
    "normalize": True, "speed_encoding": "code", "tokenizer": "linear", "cls": False,
    "pos_encoding": "sinusoidal", "causal": False, "mlp": "standard", "pool": "mean",
}
VIVIT_DEFAULTS = {"pos_encoding": "learned", "cls": False, "mlp": "standard", "pool": "mean"}
TOP_DEFAULTS = {"frames": 16, "norm_eps": 1e-6, "gelu": "erf"}


def load(path_or_text):
    """Parses a config file (or JSON text) and fills in the defaults."""
    text = path_or_text
    if not path_or_text.lstrip().startswith("{"):
        with open(path_or_text) as f:
            text = f.read()
    return complete(json.loads(text))


def complete(cfg):
    """A copy of `cfg` with every default of MODEL.md written out."""
    if "ensemble" in cfg:
        out = dict(cfg)
        out["ensemble"] = [complete(m) for m in cfg["ensemble"]]
        return out
    out = {**TOP_DEFAULTS, **cfg}
    streams = []
    for s in cfg["streams"]:
        d = NONVISUAL_DEFAULTS if s["kind"] == "nonvisual" else VIVIT_DEFAULTS
        s = {**d, **s}
        if s["kind"] == "nonvisual" and s["tokenizer"] == "ft":
            s["cls"] = True
        streams.append(s)
    out["streams"] = streams
    return out


def members(cfg):
    return cfg["ensemble"] if "ensemble" in cfg else [cfg]


def feature_width(stream):
    w = 0
    for f in stream["features"]:
        if f == "speed":
            w += 5 if stream["speed_encoding"] == "onehot" else 1
        else:
            w += FEATURE_WIDTH[f]
    return w


def steps(stream, frames):
    return frames - 1 if stream["normalize"] else frames


def input_shape(stream, frames):
    """Per-sample input shape of a stream (MODEL.md section 2)."""
    if stream["kind"] == "nonvisual":
        return (steps(stream, frames), feature_width(stream))
    h, w = stream["image_size"]
    return (frames, h, w, 3)
