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
