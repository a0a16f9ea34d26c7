//! The vitped-1 model configuration (MODEL.md section 3): parsed strictly
//! (an unknown key is an error) and validated for impossible combinations.

use serde::Deserialize;
use serde_json::Value;

use crate::io::limits::{
    MAX_FRAMES, MAX_HEADS, MAX_IMAGE_SIDE, MAX_LAYERS, MAX_MEMBERS, MAX_TOKENS, MAX_WIDTH,
};

use crate::error::{Error, Result};

/// Which GELU every block uses (`gelu`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gelu {
    /// x·Φ(x) (PyTorch `nn.GELU()`).
    Erf,
    /// The tanh approximation.
    Tanh,
}

/// A non-visual feature (docs/FORMAT.md, "Inputs").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// The box, 4 values.
    Bbox,
    /// The box centre, 2 values.
    Center,
    /// 18 joints, 36 values (zeros here).
    Pose,
    /// The ego vehicle's action.
    Speed,
    /// A zebra crossing in the scene (`annotations_traffic/`), 1 value.
    PedCrossing,
    /// A pedestrian-crossing sign in the scene, 1 value.
    PedSign,
    /// A stop sign in the scene, 1 value.
    StopSign,
    /// The traffic light facing the vehicle: red, green (both 0 for none), 2 values.
    TrafficLight,
    /// The video's road: street, parking lot, garage (one-hot), 3 values.
    RoadType,
    /// The pedestrian's body orientation (`annotations_appearance/`):
    /// front, back, left, right, 4 values (all 0 where the frame has no entry).
    Orientation,
    /// What the pedestrian carries or pushes: phone, umbrella, stroller or
    /// cart, bicycle or motorcycle, baby, other object, 6 values.
    Carrying,
}

impl Feature {
    /// The feature's name in a config.
    pub fn name(self) -> &'static str {
        match self {
            Feature::Bbox => "bbox",
            Feature::Center => "center",
            Feature::Pose => "pose",
            Feature::Speed => "speed",
            Feature::PedCrossing => "ped_crossing",
            Feature::PedSign => "ped_sign",
            Feature::StopSign => "stop_sign",
            Feature::TrafficLight => "traffic_light",
            Feature::RoadType => "road_type",
            Feature::Orientation => "orientation",
            Feature::Carrying => "carrying",
        }
    }

    /// Where the feature comes from when frames are all there is
    /// (`docs/STREAMING.md`).
    pub fn camera_source(self) -> CameraSource {
        match self {
            Feature::Bbox | Feature::Center | Feature::Speed => CameraSource::Track,
            Feature::Pose | Feature::Orientation => CameraSource::Pose,
            Feature::StopSign | Feature::TrafficLight => CameraSource::Detector,
            Feature::PedCrossing | Feature::PedSign | Feature::RoadType | Feature::Carrying => {
                CameraSource::Annotation
            }
        }
    }

    /// Whether the feature comes from JAAD's scene (`annotations_traffic/`)
    /// or appearance (`annotations_appearance/`) annotations, which a
    /// stream of frames does not give.
    pub fn is_context(self) -> bool {
        !matches!(
            self,
            Feature::Bbox | Feature::Center | Feature::Pose | Feature::Speed
        )
    }
}

/// What a feature is made from when a camera is all there is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraSource {
    /// The track's boxes (and the ego action the caller gives for `speed`).
    Track,
    /// The pose estimator's keypoints (and, for `orientation`, the track's motion).
    Pose,
    /// The detector's other COCO classes (`stop sign`, `traffic light`).
    Detector,
    /// Only a person annotating the scene knows it (zebra crossing,
    /// pedestrian-crossing sign, road type, what is carried).
    Annotation,
}

/// How `speed` reaches the model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedEncoding {
    /// One value, 0..4.
    #[default]
    Code,
    /// A one-hot vector of 5.
    Onehot,
}

/// How a non-visual stream makes tokens.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tokenizer {
    /// One token per frame.
    #[default]
    Linear,
    /// One token per (frame, feature value) (FT-Transformer).
    Ft,
}

/// Positional encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PosEncoding {
    /// Computed sin/cos.
    Sinusoidal,
    /// A learned table.
    Learned,
    /// None.
    None,
}

/// The encoder block's MLP.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mlp {
    /// fc2(gelu(fc1(x))).
    #[default]
    Standard,
    /// gelu(fc2(gelu(fc1(x)))), the Keras ViViT example's.
    GeluBoth,
}

/// How a stream pools its tokens.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pool {
    /// Mean over tokens (without the CLS).
    #[default]
    Mean,
    /// The CLS token.
    Cls,
    /// The last token.
    Last,
    /// Keep every token (for the transformer and LSTM fusions).
    None,
}

/// Which crop a ViViT stream sees (docs/FORMAT.md, "Visual inputs").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VisualInput {
    /// The enlarged, squarified box.
    LocalContext,
    /// The same, with the box itself grey.
    LocalSurround,
    /// The whole frame.
    GlobalContext,
}

/// ViViT variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Arch {
    /// One encoder over every tubelet token (ViViT model 1).
    Spatiotemporal,
    /// A spatial encoder per time slice, then a temporal one (ViViT model 2).
    Factorised,
}

fn yes() -> bool {
    true
}

/// A `nonvisual` stream (docs/FORMAT.md).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NonVisual {
    /// Unique; names the input and prefixes the tensors.
    pub name: String,
    /// Features, in input order.
    pub features: Vec<Feature>,
    /// Delta encoding against the first frame.
    #[serde(default = "yes")]
    pub normalize: bool,
    /// How `speed` is encoded.
    #[serde(default)]
    pub speed_encoding: SpeedEncoding,
    /// Token per frame or per feature value.
    #[serde(default)]
    pub tokenizer: Tokenizer,
    /// None means the default: off for `linear`, on for `ft`.
    pub cls: Option<bool>,
    /// Positional encoding.
    #[serde(default = "PosEncoding::sinusoidal")]
    pub pos_encoding: PosEncoding,
    /// Token width.
    pub d_model: usize,
    /// Attention heads.
    pub heads: usize,
    /// Encoder blocks (spatial encoder blocks when factorised).
    pub layers: usize,
    /// MLP hidden width.
    pub mlp_dim: usize,
    /// Token i attends to 0..=i only.
    #[serde(default)]
    pub causal: bool,
    /// MLP form.
    #[serde(default)]
    pub mlp: Mlp,
    /// Pooling.
    #[serde(default)]
    pub pool: Pool,
}

/// A `vivit` stream (docs/FORMAT.md).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vivit {
    /// Unique; names the input and prefixes the tensors.
    pub name: String,
    /// Which crop.
    pub input: VisualInput,
    /// `[H, W]` of the crops.
    pub image_size: [usize; 2],
    /// `[kt, kh, kw]`.
    pub tubelet: [usize; 3],
    /// Spatiotemporal or factorised.
    pub arch: Arch,
    /// Token width.
    pub d_model: usize,
    /// Attention heads.
    pub heads: usize,
    /// MLP hidden width.
    pub mlp_dim: usize,
    /// Encoder blocks (spatial encoder blocks when factorised).
    pub layers: usize,
    /// Temporal encoder blocks (factorised).
    pub temporal_layers: Option<usize>,
    /// Positional encoding.
    #[serde(default = "PosEncoding::learned")]
    pub pos_encoding: PosEncoding,
    /// CLS token(s).
    #[serde(default)]
    pub cls: bool,
    /// MLP form.
    #[serde(default)]
    pub mlp: Mlp,
    /// Pooling.
    #[serde(default)]
    pub pool: Pool,
}

// The two stream kinds default to different position encodings (MODEL.md).
impl PosEncoding {
    fn sinusoidal() -> Self {
        PosEncoding::Sinusoidal
    }
    fn learned() -> Self {
        PosEncoding::Learned
    }
}

/// One stream of a model.
#[derive(Clone, Debug)]
pub enum Stream {
    /// A `nonvisual` stream (docs/FORMAT.md).
    NonVisual(NonVisual),
    /// A `vivit` stream (docs/FORMAT.md).
    Vivit(Vivit),
}

/// How a model joins its streams (docs/FORMAT.md, "Fusion").
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fusion {
    /// Concatenate pooled streams, then GELU layers.
    ConcatFfn {
        /// Hidden widths.
        #[serde(default)]
        hidden: Vec<usize>,
    },
    /// Written `{}` so that serde refuses keys it does not know here too
    /// (a unit variant of an internally tagged enum accepts any).
    Gap {},
    /// A joint encoder over every stream's tokens.
    Transformer {
        /// Token width.
        d_model: usize,
        /// Attention heads.
        heads: usize,
        /// Encoder blocks (spatial encoder blocks when factorised).
        layers: usize,
        /// MLP hidden width.
        mlp_dim: usize,
    },
    /// A one-layer LSTM over every stream's tokens.
    Lstm {
        /// Width each stream is projected to.
        proj_dim: usize,
        /// LSTM hidden size.
        hidden_size: usize,
    },
}

/// One model (an ensemble member, or the whole file).
#[derive(Clone, Debug)]
pub struct ModelConfig {
    /// Unique; names the input and prefixes the tensors.
    pub name: Option<String>,
    /// Frames per window (T).
    pub frames: usize,
    /// The frame rate the model was trained at: a window's T frames are
    /// sampled `1/fps` s apart, whatever the camera's rate (docs/STREAMING.md).
    pub fps: f64,
    /// Every LayerNorm's epsilon.
    pub norm_eps: f32,
    /// GELU form.
    pub gelu: Gelu,
    /// Streams in config order.
    pub streams: Vec<Stream>,
    /// How they are joined.
    pub fusion: Fusion,
}

/// A parsed, validated vitped-1 config.
#[derive(Clone, Debug)]
pub enum Config {
    /// One model.
    Single(ModelConfig),
    /// Members joined by a learned sigmoid.
    Ensemble {
        /// Free text.
        name: Option<String>,
        /// The member models.
        members: Vec<ModelConfig>,
    },
}

/// Width of one frame of a feature, as it reaches the model.
pub fn feature_width(f: Feature, speed: SpeedEncoding) -> usize {
    match f {
        Feature::Bbox => 4,
        Feature::Center => 2,
        Feature::Pose => 36,
        Feature::PedCrossing | Feature::PedSign | Feature::StopSign => 1,
        Feature::TrafficLight => 2,
        Feature::RoadType => 3,
        Feature::Orientation => 4,
        Feature::Carrying => 6,
        Feature::Speed => match speed {
            SpeedEncoding::Code => 1,
            SpeedEncoding::Onehot => 5,
        },
    }
}

impl NonVisual {
    /// Whether the stream has a CLS token (always with `ft`).
    pub fn cls(&self) -> bool {
        self.cls.unwrap_or(self.tokenizer == Tokenizer::Ft)
    }
    /// Values per frame (F).
    pub fn features_width(&self) -> usize {
        self.features
            .iter()
            .map(|&f| feature_width(f, self.speed_encoding))
            .sum()
    }
    /// Time steps of the input: T-1 with the delta encoding, else T.
    pub fn steps(&self, frames: usize) -> usize {
        if self.normalize {
            frames - 1
        } else {
            frames
        }
    }
    /// Tokens after the tokenizer and the optional CLS.
    pub fn tokens(&self, frames: usize) -> usize {
        let per_step = match self.tokenizer {
            Tokenizer::Linear => 1,
            Tokenizer::Ft => self.features_width(),
        };
        self.steps(frames) * per_step + usize::from(self.cls())
    }
}

impl Vivit {
    /// Tokens along (t, h, w) for `frames` frames.
    pub fn grid(&self, frames: usize) -> [usize; 3] {
        [
            frames / self.tubelet[0],
            self.image_size[0] / self.tubelet[1],
            self.image_size[1] / self.tubelet[2],
        ]
    }
    /// Tokens of the stream's final output (what `pool: none` keeps).
    pub fn tokens(&self, frames: usize) -> usize {
        let [nt, nh, nw] = self.grid(frames);
        let cls = usize::from(self.cls);
        match self.arch {
            Arch::Spatiotemporal => nt * nh * nw + cls,
            Arch::Factorised => nt + cls,
        }
    }
}

impl Stream {
    /// The stream's name.
    pub fn name(&self) -> &str {
        match self {
            Stream::NonVisual(s) => &s.name,
            Stream::Vivit(s) => &s.name,
        }
    }
    /// The stream's token width.
    pub fn d_model(&self) -> usize {
        match self {
            Stream::NonVisual(s) => s.d_model,
            Stream::Vivit(s) => s.d_model,
        }
    }
    /// The stream's pooling.
    pub fn pool(&self) -> Pool {
        match self {
            Stream::NonVisual(s) => s.pool,
            Stream::Vivit(s) => s.pool,
        }
    }
    /// Tokens the stream's encoder sees.
    pub fn tokens(&self, frames: usize) -> usize {
        match self {
            Stream::NonVisual(s) => s.tokens(frames),
            Stream::Vivit(s) => s.tokens(frames),
        }
    }
    /// The input shape without the batch axis (MODEL.md section 2).
    pub fn input_shape(&self, frames: usize) -> Vec<usize> {
        match self {
            Stream::NonVisual(s) => vec![s.steps(frames), s.features_width()],
            Stream::Vivit(s) => vec![frames, s.image_size[0], s.image_size[1], 3],
        }
    }
}

/// A config error in the user's terms: one `config:` prefix (nested
/// parses add their own), the line of an unknown key or value, and the
/// accepted one nearest to it.
fn explain(text: &str, msg: &str) -> String {
    let mut m = msg;
    while let Some(rest) = m.strip_prefix("config: ") {
        m = rest;
    }
    let quoted = |pre: &str| {
        let (_, rest) = m.split_once(pre)?;
        rest.split_once('`').map(|(bad, _)| bad.to_string())
    };
    let Some(bad) = quoted("unknown field `").or_else(|| quoted("unknown variant `")) else {
        return m.to_string();
    };
    let expected: Vec<&str> = m
        .split_once("expected one of ")
        .or_else(|| m.split_once("expected "))
        .map(|(_, e)| {
            e.split([',', ' '])
                .map(|w| w.trim_matches('`'))
                .filter(|w| !w.is_empty() && *w != "or")
                .collect()
        })
        .unwrap_or_default();
    let near = expected
        .iter()
        .map(|e| (edit_distance(&bad, e), *e))
        .min()
        .filter(|(d, _)| *d <= (bad.len() / 3).max(2));
    let line = text
        .lines()
        .position(|l| l.contains(&format!("\"{bad}\"")))
        .map(|i| i + 1);
    let mut out = line.map(|l| format!("line {l}: ")).unwrap_or_default();
    out.push_str(m);
    if let Some((_, n)) = near {
        out.push_str(&format!(" (did you mean `{n}`?)"));
    }
    out
}

/// Levenshtein distance: insertions, deletions and substitutions.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let up = row[j + 1];
            row[j + 1] = (up + 1).min(row[j] + 1).min(diag + usize::from(ca != *cb));
            diag = up;
        }
    }
    row[b.len()]
}

fn err(msg: impl Into<String>) -> Error {
    Error::Config(msg.into())
}

fn take<T: serde::de::DeserializeOwned>(v: Value, what: &str) -> Result<T> {
    serde_json::from_value(v).map_err(|e| err(format!("{what}: {e}")))
}

/// The keys of one model's config; `format` only at a file's top level.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelKeys {
    #[serde(default)]
    format: Option<String>,
    #[serde(default)]
    name: Option<String>,
    #[serde(default = "default_frames")]
    frames: usize,
    #[serde(default = "default_fps")]
    fps: f64,
    #[serde(default = "default_norm_eps")]
    norm_eps: f32,
    #[serde(default = "default_gelu")]
    gelu: Gelu,
    streams: Vec<StreamKeys>,
    fusion: Fusion,
}

/// A stream's keys, picked by its `kind`.
#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum StreamKeys {
    Nonvisual(NonVisual),
    /// A `vivit` stream (docs/FORMAT.md).
    Vivit(Vivit),
}

fn default_frames() -> usize {
    16
}
/// JAAD's videos, which every shipped model was trained on (docs/JAAD.md).
fn default_fps() -> f64 {
    30.0
}
fn default_norm_eps() -> f32 {
    1e-6
}
fn default_gelu() -> Gelu {
    Gelu::Erf
}

impl Config {
    /// Reads, parses and validates a config file; errors name the file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = crate::io::read_text(path)?;
        Self::parse(&text).map_err(|e| match e {
            crate::Error::Config(m) => crate::Error::Config(format!("{}: {m}", path.display())),
            e => e,
        })
    }

    /// Parses and validates a config from its JSON text. An unknown key or
    /// value is named with its line and the nearest accepted one.
    pub fn parse(text: &str) -> Result<Self> {
        Self::parse_text(text).map_err(|e| match e {
            Error::Config(m) => Error::Config(explain(text, &m)),
            e => e,
        })
    }

    fn parse_text(text: &str) -> Result<Self> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| err(format!("not valid JSON: {e}")))?;
        let Value::Object(obj) = v else {
            return Err(err("must be a JSON object"));
        };
        match obj.get("format").and_then(Value::as_str) {
            Some("vitped-1") => {}
            Some(other) => {
                return Err(err(format!(
                    "`format` is `{other}`; this engine reads `vitped-1`"
                )))
            }
            None => return Err(err("missing `format` (expected \"vitped-1\")")),
        }
        if let Some(members) = obj.get("ensemble") {
            for k in obj.keys() {
                if !["format", "name", "ensemble"].contains(&k.as_str()) {
                    return Err(err(format!(
                        "unknown key `{k}` in an ensemble config (expected format, name, ensemble)"
                    )));
                }
            }
            let Value::Array(members) = members else {
                return Err(err("`ensemble` must be a list of member configs"));
            };
            if members.is_empty() {
                return Err(err("`ensemble` is empty"));
            }
            limit(members.len(), MAX_MEMBERS, "ensemble members")?;
            let mut out = Vec::new();
            for (i, m) in members.iter().enumerate() {
                let Value::Object(mo) = m else {
                    return Err(err(format!("ensemble[{i}] must be an object")));
                };
                if mo.contains_key("format") {
                    return Err(err(format!(
                        "ensemble[{i}] must not have `format` (only the file's top level has it)"
                    )));
                }
                if mo.contains_key("ensemble") {
                    return Err(err(format!(
                        "ensemble[{i}]: nested ensembles are not supported"
                    )));
                }
                out.push(parse_model(mo, &format!("ensemble[{i}]"))?);
            }
            let name = take(obj.get("name").cloned().unwrap_or(Value::Null), "name")?;
            let cfg = Config::Ensemble { name, members: out };
            cfg.check_shared_inputs()?;
            return Ok(cfg);
        }
        Ok(Config::Single(parse_model(&obj, "config")?))
    }

    /// The models of the file (one unless an ensemble).
    pub fn members(&self) -> &[ModelConfig] {
        match self {
            Config::Single(m) => std::slice::from_ref(m),
            Config::Ensemble { members, .. } => members,
        }
    }

    /// Every feature a non-visual stream of any member reads, in stream
    /// order (a feature read twice appears twice).
    pub fn nonvisual_features(&self) -> Vec<Feature> {
        self.members()
            .iter()
            .flat_map(|m| &m.streams)
            .filter_map(|s| match s {
                Stream::NonVisual(n) => Some(n.features.iter().copied()),
                Stream::Vivit(_) => None,
            })
            .flatten()
            .collect()
    }

    /// The file's `name`.
    pub fn name(&self) -> Option<&str> {
        match self {
            Config::Single(m) => m.name.as_deref(),
            Config::Ensemble { name, .. } => name.as_deref(),
        }
    }

    /// Every input the model reads: (stream name, shape without batch), first use first.
    pub fn inputs(&self) -> Vec<(String, Vec<usize>)> {
        let mut out: Vec<(String, Vec<usize>)> = Vec::new();
        for m in self.members() {
            for s in &m.streams {
                if !out.iter().any(|(n, _)| n == s.name()) {
                    out.push((s.name().to_string(), s.input_shape(m.frames)));
                }
            }
        }
        out
    }

    fn check_shared_inputs(&self) -> Result<()> {
        let mut seen: Vec<(String, Vec<usize>, usize)> = Vec::new();
        for (i, m) in self.members().iter().enumerate() {
            for s in &m.streams {
                let shape = s.input_shape(m.frames);
                if let Some((_, other, j)) = seen.iter().find(|(n, _, _)| n == s.name()) {
                    if *other != shape {
                        return Err(err(format!(
                            "input `{}` is read by ensemble members {j} and {i} with different shapes {other:?} and {shape:?}",
                            s.name()
                        )));
                    }
                } else {
                    seen.push((s.name().to_string(), shape, i));
                }
            }
        }
        Ok(())
    }
}

fn parse_model(obj: &serde_json::Map<String, Value>, at: &str) -> Result<ModelConfig> {
    let keys: ModelKeys = take(Value::Object(obj.clone()), at)?;
    let _ = keys.format; // checked by the caller
    if keys.frames == 0 {
        return Err(err(format!("{at}.frames must be at least 1")));
    }
    limit(keys.frames, MAX_FRAMES, &format!("{at}.frames"))?;
    if !(keys.fps.is_finite() && (1.0..=1000.0).contains(&keys.fps)) {
        return Err(err(format!(
            "{at}.fps must be a frame rate from 1 to 1000, found {}",
            keys.fps
        )));
    }
    if !(keys.norm_eps > 0.0 && keys.norm_eps.is_finite()) {
        return Err(err(format!(
            "{at}.norm_eps must be a positive number, found {}",
            keys.norm_eps
        )));
    }
    if keys.streams.is_empty() {
        return Err(err(format!("{at}.streams is empty")));
    }
    let mut streams = Vec::new();
    for (i, s) in keys.streams.into_iter().enumerate() {
        let here = format!("{at}.streams[{i}]");
        let stream = match s {
            StreamKeys::Nonvisual(n) => Stream::NonVisual(n),
            StreamKeys::Vivit(v) => Stream::Vivit(v),
        };
        validate_stream(
            &stream,
            keys.frames,
            &format!("{here} (`{}`)", stream.name()),
        )?;
        if streams.iter().any(|o: &Stream| o.name() == stream.name()) {
            return Err(err(format!(
                "{here}: stream name `{}` is used twice",
                stream.name()
            )));
        }
        streams.push(stream);
    }
    validate_fusion(&keys.fusion, &streams, &format!("{at}.fusion"))?;
    Ok(ModelConfig {
        name: keys.name,
        frames: keys.frames,
        fps: keys.fps,
        norm_eps: keys.norm_eps,
        gelu: keys.gelu,
        streams,
        fusion: keys.fusion,
    })
}

fn positive(v: usize, what: &str) -> Result<()> {
    if v == 0 {
        return Err(err(format!("{what} must be at least 1")));
    }
    Ok(())
}

fn limit(v: usize, max: usize, what: &str) -> Result<()> {
    crate::io::limits::at_most(v, max, what)
        .map(|_| ())
        .map_err(err)
}

fn check_dims(at: &str, d_model: usize, heads: usize, mlp_dim: usize) -> Result<()> {
    positive(d_model, &format!("{at}: d_model"))?;
    positive(heads, &format!("{at}: heads"))?;
    positive(mlp_dim, &format!("{at}: mlp_dim"))?;
    limit(d_model, MAX_WIDTH, &format!("{at}: d_model"))?;
    limit(heads, MAX_HEADS, &format!("{at}: heads"))?;
    limit(mlp_dim, MAX_WIDTH, &format!("{at}: mlp_dim"))?;
    if !d_model.is_multiple_of(heads) {
        return Err(err(format!(
            "{at}: d_model {d_model} is not a multiple of heads {heads}"
        )));
    }
    Ok(())
}

fn validate_stream(s: &Stream, frames: usize, at: &str) -> Result<()> {
    if s.name().is_empty() {
        return Err(err(format!("{at}: `name` is empty")));
    }
    match s {
        Stream::NonVisual(n) => validate_nonvisual(n, frames, at),
        Stream::Vivit(v) => validate_vivit(v, frames, at),
    }
}

fn validate_nonvisual(n: &NonVisual, frames: usize, at: &str) -> Result<()> {
    check_dims(at, n.d_model, n.heads, n.mlp_dim)?;
    limit(n.layers, MAX_LAYERS, &format!("{at}: layers"))?;
    if n.features.is_empty() {
        return Err(err(format!("{at}: `features` is empty")));
    }
    for (i, f) in n.features.iter().enumerate() {
        if n.features[..i].contains(f) {
            return Err(err(format!("{at}: feature {f:?} is listed twice")));
        }
    }
    if n.tokenizer == Tokenizer::Ft && n.cls == Some(false) {
        return Err(err(format!(
            "{at}: the `ft` tokenizer always has a CLS token; `cls: false` is not allowed with it"
        )));
    }
    if n.normalize && frames < 2 {
        return Err(err(format!("{at}: `normalize` needs at least 2 frames")));
    }
    if n.pool == Pool::Cls && !n.cls() {
        return Err(err(format!("{at}: `pool: cls` needs `cls: true`")));
    }
    limit(n.tokens(frames), MAX_TOKENS, &format!("{at}: tokens"))?;
    if n.pool == Pool::Mean && n.tokens(frames) <= usize::from(n.cls()) {
        return Err(err(format!(
            "{at}: `pool: mean` has no token besides the CLS to average"
        )));
    }
    Ok(())
}

fn validate_vivit(v: &Vivit, frames: usize, at: &str) -> Result<()> {
    check_dims(at, v.d_model, v.heads, v.mlp_dim)?;
    limit(v.layers, MAX_LAYERS, &format!("{at}: layers"))?;
    limit(
        v.temporal_layers.unwrap_or(0),
        MAX_LAYERS,
        &format!("{at}: temporal_layers"),
    )?;
    let [kt, kh, kw] = v.tubelet;
    let [h, w] = v.image_size;
    limit(h.max(w), MAX_IMAGE_SIDE, &format!("{at}: image_size"))?;
    if kt == 0 || kh == 0 || kw == 0 || h == 0 || w == 0 {
        return Err(err(format!(
            "{at}: tubelet and image_size must be positive"
        )));
    }
    if !frames.is_multiple_of(kt) || h % kh != 0 || w % kw != 0 {
        return Err(err(format!(
            "{at}: tubelet {:?} does not divide frames × image_size {:?}",
            v.tubelet,
            [frames, h, w]
        )));
    }
    let [nt, nh, nw] = [frames / kt, h / kh, w / kw];
    limit(nt * nh * nw, MAX_TOKENS, &format!("{at}: tokens"))?;
    if v.pos_encoding == PosEncoding::None {
        return Err(err(format!(
            "{at}: `pos_encoding` of a vivit stream is `learned` or `sinusoidal`"
        )));
    }
    if v.pool == Pool::Last {
        return Err(err(format!(
            "{at}: `pool` of a vivit stream is `mean`, `cls` or `none`"
        )));
    }
    if v.pool == Pool::Cls && !v.cls {
        return Err(err(format!("{at}: `pool: cls` needs `cls: true`")));
    }
    match (v.arch, v.temporal_layers) {
        (Arch::Factorised, None) => {
            return Err(err(format!(
                "{at}: a factorised stream needs `temporal_layers`"
            )))
        }
        (Arch::Spatiotemporal, Some(_)) => {
            return Err(err(format!(
                "{at}: `temporal_layers` applies to factorised streams only"
            )))
        }
        _ => {}
    }
    Ok(())
}

fn validate_fusion(f: &Fusion, streams: &[Stream], at: &str) -> Result<()> {
    let check_pool = |ok: &dyn Fn(Pool) -> bool, need: &str| -> Result<()> {
        for s in streams {
            if !ok(s.pool()) {
                return Err(err(format!(
                    "{at}: stream `{}` has `pool: {}`, but this fusion needs {need}",
                    s.name(),
                    format!("{:?}", s.pool()).to_lowercase()
                )));
            }
        }
        Ok(())
    };
    match f {
        Fusion::ConcatFfn { hidden } => {
            check_pool(&|p| p != Pool::None, "every stream pooled (not `none`)")?;
            if hidden.contains(&0) {
                return Err(err(format!("{at}: hidden widths must be at least 1")));
            }
            limit(hidden.len(), MAX_LAYERS, &format!("{at}: hidden layers"))?;
            for &h in hidden {
                limit(h, MAX_WIDTH, &format!("{at}: hidden width"))?;
            }
        }
        Fusion::Gap {} => check_pool(&|p| p == Pool::Mean, "`pool: mean` on every stream")?,
        Fusion::Transformer {
            d_model,
            heads,
            mlp_dim,
            layers,
        } => {
            check_pool(&|p| p == Pool::None, "`pool: none` on every stream")?;
            check_dims(at, *d_model, *heads, *mlp_dim)?;
            limit(*layers, MAX_LAYERS, &format!("{at}: layers"))?;
        }
        Fusion::Lstm {
            proj_dim,
            hidden_size,
        } => {
            check_pool(&|p| p == Pool::None, "`pool: none` on every stream")?;
            positive(*proj_dim, &format!("{at}: proj_dim"))?;
            positive(*hidden_size, &format!("{at}: hidden_size"))?;
            limit(*proj_dim, MAX_WIDTH, &format!("{at}: proj_dim"))?;
            limit(*hidden_size, MAX_WIDTH, &format!("{at}: hidden_size"))?;
        }
    }
    Ok(())
}
