//! vitped: an inference engine for the VIT-Ped pedestrian crossing-intention
//! models, on any wgpu adapter through hand-written WGSL kernels, with a CPU
//! reference backend that computes the same op set.

pub mod backend;
pub mod bench;
pub mod cli;
pub mod config;
pub mod cpu;
pub mod data;
pub mod error;
pub mod gpu;
pub mod graph;
pub mod io;
pub mod limits;
pub mod metrics;
pub mod model;
pub mod ops;
pub mod plots;
pub mod rng;
pub mod session;
pub mod tensor;

pub use backend::{Backend, Plan};
pub use error::{Error, Result};
pub use model::Model;
pub use session::{Prediction, Session};
