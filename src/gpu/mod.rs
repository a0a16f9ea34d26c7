//! The GPU backend: adapter choice, the kernels of every op (Rust side in
//! `kernels/`, WGSL in `shaders/`), compiled pipelines, and plans that run
//! a graph with one queue submission per batch.

pub mod context;
pub mod kernel;
pub mod kernels;
pub mod lower;
pub mod pipelines;
pub mod plan;
mod profile;

pub use crate::runtime::options::{ConvKernel, KernelFamily};
pub use context::{AdapterInfo, AdapterRequest, GpuContext, WgpuBackend, INSTALL_HINT};
pub use plan::GpuPlan;
