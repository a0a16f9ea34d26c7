#![warn(missing_docs)]
//! vitped: an inference engine for the VIT-Ped pedestrian crossing-intention
//! models (a transformer over box / pose / speed tracks, and video vision
//! transformers over image crops), on any wgpu adapter through hand-written
//! WGSL kernels, with a fast CPU backend that computes the same op set and a plain
//! reference backend that both are checked against.
//!
//! # How the pieces fit
//!
//! A model file (`docs/FORMAT.md`) is a config plus tensors: [`Model::load`]
//! checks one against the other. [`Model::graph`] builds it, for a batch
//! size, into a [`graph::Graph`]: values and a list of [`ops`]. A
//! [`Backend`] plans a graph once (buffers, pipelines, bind groups) into a
//! [`Plan`] that is run many times; [`Session`] does that for you and feeds
//! any number of samples in batches, checking every input.
//!
//! ```
//! use std::collections::BTreeMap;
//! use vitped::{io::tensor::Tensor, Backend, Model, Session};
//!
//! let model = Model::load("weights/bbox-only-jaad_all.safetensors".as_ref())?;
//! assert_eq!(model.inputs(), [("bbox".to_string(), vec![15, 4])]);
//! let mut cpu = Session::new(&model, &Backend::cpu(), 8, &[])?;
//! // A pedestrian drifting right: box deltas from the first of 16 frames.
//! let deltas: Vec<f32> = (1..16).flat_map(|t| [t as f32 * 4.0, 0.0, t as f32 * 4.0, 0.0]).collect();
//! let inputs = BTreeMap::from([("bbox".to_string(), Tensor::new(vec![1, 15, 4], deltas))]);
//! let p = cpu.predict(&inputs)?.probability[0];
//! assert!((0.0..=1.0).contains(&p));
//! # Ok::<(), vitped::Error>(())
//! ```
//!
//! On a GPU, pass `Backend::gpu(Arc::new(GpuContext::new(&AdapterRequest::default())?))`
//! instead (see the README's library section). Data for the benchmark comes
//! from [`data`] (JAAD, `docs/JAAD.md`) and is scored by [`metrics`].
//! `docs/ARCHITECTURE.md` maps the folders; `docs/LIMITS.md` lists the sizes
//! every loader accepts.

pub mod capi;
pub mod config;
pub mod cpu;
pub mod data;
pub mod error;
pub mod gpu;
pub mod graph;
pub mod io;
pub mod media;
pub mod metrics;
pub mod model;
pub mod ops;
pub mod passes;
pub mod perception;
pub mod reference;
pub mod rng;
pub mod runtime;

pub use error::{Error, Result};
pub use model::Model;
pub use runtime::backend::{Backend, Device, Plan};
pub use runtime::options::PlanOptions;
pub use runtime::session::{Prediction, Session};

/// The README's code blocks, compiled and run as doctests.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;
