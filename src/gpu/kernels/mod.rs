//! The GPU side of every op: each file holds one op's kernels (their WGSL,
//! parameter struct and workgroup size) and turns the op into launches.

mod add;
mod add_positions;
mod attention;
mod concat;
mod conv2d;
mod crop_resize;
mod encoder_block;
mod feature_tokens;
mod layer_norm;
mod linear;
mod lstm_recurrent;
mod mean_pool;
mod patch_embed;
mod patchify;
mod pool_resize;
mod softmax;
mod unary;

pub use linear::activation_constants;

use super::kernel::{KernelSource, Launch, Target};
use crate::error::Result;
use crate::ops::*;

/// What each op implements on the GPU.
pub trait GpuOp {
    /// Every kernel this op may launch (for the registry and its tests).
    fn kernels() -> Vec<&'static KernelSource>
    where
        Self: Sized;
    /// The dispatches that compute the op on `target`, in order.
    fn launches(&self, target: &Target) -> Result<Vec<Launch>>;
}

macro_rules! gpu_dispatch {
    ($($variant:ident($ty:ident)),* $(,)?) => {
        /// The dispatches of any op.
        pub fn launches(op: &Op, target: &Target) -> Result<Vec<Launch>> {
            match op { $(Op::$variant(o) => o.launches(target)),* }
        }

        /// Every kernel of every op: the registry, made from the op list.
        pub fn all_kernels() -> Vec<&'static KernelSource> {
            let mut all = Vec::new();
            $(all.extend(<$ty as GpuOp>::kernels());)*
            all
        }
    };
}
crate::for_each_op!(gpu_dispatch);

/// How the linear layer (and with it the row reductions) is computed.
/// Software adapters run the register-blocked kernel and one-invocation-per-row
/// LayerNorm best (workgroup barriers are costly there); hardware GPUs favour
/// the workgroup-memory tiled linear and the workgroup-per-row LayerNorm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LinearVariant {
    /// 4×4 outputs per invocation, no workgroup memory (software adapters).
    Blocked,
    /// 64×64 tiles in workgroup memory (hardware GPUs).
    Tiled,
    /// 2×8 outputs per invocation, weights shared across an 8-lane subgroup
    /// (software adapters with 8-lane subgroups: lavapipe on 256-bit SIMD).
    Subgroup,
}

impl LinearVariant {
    /// The variant vitped picks for a device type, and whether its subgroups
    /// are on and exactly 8 lanes wide.
    pub fn for_adapter(device_type: wgpu::DeviceType, subgroup8: bool) -> Self {
        match device_type {
            wgpu::DeviceType::Cpu if subgroup8 => LinearVariant::Subgroup,
            wgpu::DeviceType::Cpu => LinearVariant::Blocked,
            _ => LinearVariant::Tiled,
        }
    }
}
