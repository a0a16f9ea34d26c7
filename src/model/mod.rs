//! Models are data: a config plus tensors, built into a graph for a batch
//! size. Nothing here touches wgpu.

pub mod builder;
pub mod cnn;
pub mod fusion;
pub mod presets;
pub mod streams;
pub mod weights;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use builder::Builder;
use weights::{Param, RandomInit, WeightSource, Weights};

use crate::config::{Config, Gelu, ModelConfig, Stream};
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::io::tensor::Tensor;
use crate::ops::{Activation, CopyPart, ValueId};

/// The metadata key that holds a model file's config (docs/FORMAT.md).
pub const CONFIG_KEY: &str = crate::io::formats::MODEL_CONFIG_KEY;

/// A vitped-1 model: its config and its tensors, checked against each other.
/// [`Model::graph`] builds it for a batch size; a [`crate::Session`] runs it.
/// Cloning shares the tensors.
#[derive(Clone)]
pub struct Model {
    /// The parsed, validated config.
    pub config: Config,
    /// The config as stored in the file.
    pub config_json: String,
    weights: Weights,
    /// Dtype of each tensor as stored (f16/bf16 are widened at load).
    pub dtypes: BTreeMap<String, String>,
    /// The file's other metadata, e.g. `vitped.trained` (how the weights were made).
    pub metadata: BTreeMap<String, String>,
}

/// The metadata key of the training record the shipped models carry.
pub const TRAINED_KEY: &str = "vitped.trained";

/// The metadata key [`Model::init`] sets (its seed): random weights.
pub const INIT_KEY: &str = "vitped.init";

impl crate::io::formats::VitpedFile for Model {
    const KIND: crate::io::formats::FileKind = crate::io::formats::FileKind::Model;
    fn from_checked(file: crate::io::TensorFile, _path: &Path) -> Result<Self> {
        Self::from_file(file)
    }
}

impl Model {
    /// Loads and fully checks a vitped-1 file.
    ///
    /// # Errors
    /// [`Error::Io`], [`Error::Safetensors`] (not a vitped-1 file, in words),
    /// [`Error::Config`], [`Error::Tensor`] (missing, extra, mis-shaped or
    /// non-finite tensors, by name).
    pub fn load(path: &Path) -> Result<Self> {
        crate::io::formats::load(path)
    }

    /// A model file's bytes in memory (e.g. [`crate::io::assets::BBOX_MODEL`]);
    /// `name` names them in errors.
    ///
    /// # Errors
    /// As [`Model::load`].
    pub fn from_bytes(bytes: &[u8], name: &Path) -> Result<Self> {
        crate::io::formats::from_bytes(bytes, name)
    }

    /// The shipped box model (`weights/bbox-only-jaad_all.safetensors`),
    /// embedded in the build.
    ///
    /// # Errors
    /// None in practice: the embedded file is checked by the tests.
    #[cfg(feature = "shipped")]
    pub fn shipped_bbox() -> Result<Self> {
        Self::from_bytes(
            crate::io::assets::BBOX_MODEL,
            Path::new(crate::io::assets::BBOX_MODEL_NAME),
        )
    }

    /// The shipped pixel-path model (`weights/pixel-jaad_beh.safetensors`:
    /// boxes, orientation, stop signs and traffic lights, all from a
    /// camera), embedded in the build.
    ///
    /// # Errors
    /// None in practice: the embedded file is checked by the tests.
    #[cfg(feature = "shipped")]
    pub fn shipped_pixel() -> Result<Self> {
        Self::from_bytes(
            crate::io::assets::PIXEL_MODEL,
            Path::new(crate::io::assets::PIXEL_MODEL_NAME),
        )
    }

    fn from_file(file: crate::io::TensorFile) -> Result<Self> {
        // `io::formats` checked the kind: the key is there.
        let json = file.metadata.get(CONFIG_KEY).cloned().unwrap_or_default();
        let mut m = Self::from_tensors(&json, file.tensors)?;
        m.dtypes = file.dtypes;
        m.metadata = file
            .metadata
            .iter()
            .filter(|(k, _)| k.as_str() != CONFIG_KEY)
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        Ok(m)
    }

    /// Checks every tensor against what the config implies: missing, wrongly
    /// shaped and unexpected tensors are errors naming the tensor.
    pub fn from_tensors(config_json: &str, tensors: BTreeMap<String, Tensor>) -> Result<Self> {
        let config = Config::parse(config_json)?;
        let weights = Weights::new(tensors);
        build(&config, &weights, 1)?;
        if let Some(extra) = weights.unused().first() {
            return Err(Error::tensor(
                extra.clone(),
                "unexpected: the config has no place for it",
            ));
        }
        Ok(Model {
            config,
            config_json: config_json.to_string(),
            weights,
            dtypes: BTreeMap::new(),
            metadata: BTreeMap::new(),
        })
    }

    /// A model with seeded random weights (PyTorch-like init, README "Decisions").
    ///
    /// # Errors
    /// [`Error::Config`], also for a model over `limits::MAX_PARAMETERS`.
    pub fn init(config_json: &str, seed: u64) -> Result<Self> {
        let config = Config::parse(config_json)?;
        let init = RandomInit::new(seed);
        build(&config, &init, 1)?;
        let mut model = Self::from_tensors(config_json, init.into_tensors())?;
        model
            .metadata
            .insert(INIT_KEY.into(), format!("{{\"seed\": {seed}}}"));
        Ok(model)
    }

    /// Whether the weights are [`Model::init`]'s random ones, never trained
    /// since: their probabilities are noise.
    pub fn is_untrained(&self) -> bool {
        self.metadata.contains_key(INIT_KEY) && !self.metadata.contains_key(TRAINED_KEY)
    }

    /// The model as a graph for `batch` samples per run.
    ///
    /// # Errors
    /// [`Error::Plan`] for a batch of 0 or over `limits::MAX_BATCH`.
    pub fn graph(&self, batch: usize) -> Result<Graph> {
        check_batch(batch)?;
        build(&self.config, &self.weights, batch)
    }

    /// Every tensor's name and shape, sorted by name.
    pub fn tensors(&self) -> impl Iterator<Item = (&String, &Vec<usize>)> {
        self.weights.iter()
    }

    /// The model with every factorised ViViT stream's spatial encoder taken
    /// out: such a stream reads input `{prefix}{name}.slices [B, nt, d]`, the
    /// outputs of [`Model::slice_graph`] for its nt time slices (streaming
    /// computes each slice once, when its last frame arrives).
    pub fn graph_from_slices(&self, batch: usize) -> Result<Graph> {
        check_batch(batch)?;
        build_with(&self.config, &self.weights, batch, true)
    }

    /// One time slice (kt frames) per sample through the spatial encoder of
    /// every factorised ViViT stream: inputs `{prefix}{name}.clip [B, kt, H,
    /// W, 3]`, outputs (`Graph::outputs`) `{prefix}{name}.slices [B, d]`.
    /// None when the model has no factorised stream.
    pub fn slice_graph(&self, batch: usize) -> Result<Option<Graph>> {
        check_batch(batch)?;
        let mut b = Builder::new(&self.weights, batch);
        let ensemble = matches!(self.config, Config::Ensemble { .. });
        for (i, m) in self.config.members().iter().enumerate() {
            b.prefix = if ensemble {
                format!("members.{i}.")
            } else {
                String::new()
            };
            b.eps = m.norm_eps;
            b.act = activation(m.gelu);
            for s in &m.streams {
                if let Stream::Vivit(v) = s {
                    if v.arch == crate::config::Arch::Factorised {
                        streams::slice_of(&mut b, v)?;
                    }
                }
            }
        }
        Ok(self.has_factorised_streams().then_some(b.g))
    }

    /// Whether any stream (of any member) is a factorised ViViT, whose time
    /// slices [`Model::slice_graph`] computes apart.
    pub fn has_factorised_streams(&self) -> bool {
        self.config.members().iter().any(|m| {
            m.streams
                .iter()
                .any(|s| matches!(s, Stream::Vivit(v) if v.arch == crate::config::Arch::Factorised))
        })
    }

    /// The number of parameters (elements of all tensors).
    pub fn parameter_count(&self) -> usize {
        self.tensors()
            .map(|(_, s)| s.iter().product::<usize>())
            .sum()
    }

    /// Writes the model (f32 tensors, config and metadata) atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut tensors = BTreeMap::new();
        for (name, shape) in self.weights.iter() {
            let data = self.weights.get(name, shape, Param::NormBias)?;
            tensors.insert(name.clone(), Tensor::new(shape.clone(), data.to_vec()));
        }
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        meta.insert(CONFIG_KEY.to_string(), self.config_json.clone());
        crate::io::write(path, &tensors, meta)
    }

    /// Input names and their shapes without the batch axis.
    pub fn inputs(&self) -> Vec<(String, Vec<usize>)> {
        self.config.inputs()
    }
}

/// A batch size between 1 and `limits::MAX_BATCH`.
fn check_batch(batch: usize) -> Result<()> {
    if batch == 0 {
        return Err(Error::Plan("batch size must be at least 1".into()));
    }
    crate::io::limits::at_most(batch, crate::io::limits::MAX_BATCH, "the batch size")
        .map(|_| ())
        .map_err(Error::Plan)
}

fn activation(g: Gelu) -> Activation {
    match g {
        Gelu::Erf => Activation::GeluErf,
        Gelu::Tanh => Activation::GeluTanh,
    }
}

/// One member: its streams, fusion and head. Returns the probability `[B]`.
fn build_member(b: &mut Builder, m: &ModelConfig) -> Result<ValueId> {
    b.eps = m.norm_eps;
    b.act = activation(m.gelu);
    let mut outs = Vec::new();
    for s in &m.streams {
        outs.push(match s {
            Stream::NonVisual(n) => streams::nonvisual(b, n, m.frames)?,
            Stream::Vivit(v) => streams::vivit(b, v, m.frames)?,
        });
    }
    let (x, width) = fusion::fuse(b, &m.fusion, &m.streams, outs)?;
    b.tap("fusion.out", x);
    let (logit, prob) = fusion::head(b, x, width, "head")?;
    b.tap("logit", logit);
    b.tap("probability", prob);
    Ok(prob)
}

/// The whole model as a graph for `batch` samples. Output `probability` `[B]`.
/// Builds the graph of `config` for `batch`, taking tensors from `weights`.
pub fn build(config: &Config, weights: &dyn WeightSource, batch: usize) -> Result<Graph> {
    build_with(config, weights, batch, false)
}

/// As [`build`]; with `slices_as_inputs`, factorised ViViT streams read their
/// spatial outputs from `streams::slices_input` inputs `[B, nt, d]`.
pub fn build_with(
    config: &Config,
    weights: &dyn WeightSource,
    batch: usize,
    slices_as_inputs: bool,
) -> Result<Graph> {
    let mut b = Builder::new(weights, batch);
    b.slices_as_inputs = slices_as_inputs;
    match config {
        Config::Single(m) => {
            build_member(&mut b, m)?;
        }
        Config::Ensemble { members, .. } => {
            let mut probs = Vec::new();
            for (i, m) in members.iter().enumerate() {
                b.prefix = format!("members.{i}.");
                probs.push(build_member(&mut b, m)?);
            }
            b.prefix.clear();
            let count = probs.len();
            let parts = probs
                .iter()
                .enumerate()
                .map(|(i, &p)| CopyPart {
                    src: p,
                    src_stride: 1,
                    src_offset: 0,
                    len: 1,
                    dst_offset: i,
                })
                .collect();
            let p = b.concat(parts, batch, count, "ensemble.members")?;
            let (logit, prob) = fusion::head(&mut b, p, count, "ensemble.combine")?;
            b.tap("logit", logit);
            b.tap("probability", prob);
        }
    }
    Ok(b.g)
}
