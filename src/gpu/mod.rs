//! The GPU backend: adapter choice, the WGSL kernel cache, and plans that run
//! a graph with one queue submission per batch.

pub mod context;
pub mod kernels;
pub mod plan;

pub use context::{AdapterRequest, GpuContext, INSTALL_HINT};
pub use kernels::LinearVariant;
pub use plan::{GpuPlan, GpuRun};
