use super::GpuOp;
use crate::error::{Error, Result};
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Attention;

crate::wgsl_params! {
    pub struct AttentionParams { tokens: u32, heads: u32, head_dim: u32, causal: u32, scale: f32 }
}

/// Head channels as vec4: head_dim a multiple of 4.
static VEC4: Kernel<AttentionParams> = Kernel::new(
    "attention",
    include_str!("../../../shaders/attention.wgsl"),
    "main",
    [64, 1, 1],
    false,
);
static SCALAR: Kernel<AttentionParams> = Kernel::new(
    "attention_scalar",
    include_str!("../../../shaders/attention_scalar.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

/// The kernels keep a head's q and accumulator in private arrays of this size.
const MAX_HEAD_DIM: usize = 128;

impl GpuOp for Attention {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&VEC4.src, &SCALAR.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        if self.head_dim > MAX_HEAD_DIM {
            return Err(Error::Plan(format!(
                "attention head width {} is over the GPU kernel's {MAX_HEAD_DIM}",
                self.head_dim
            )));
        }
        let vec4 = self.head_dim.is_multiple_of(4);
        let lanes = if vec4 {
            self.head_dim / 4
        } else {
            self.head_dim
        };
        // Loop trips per invocation: q load, 4-key blocks, ≤3 single keys, store.
        let trips = 2 * lanes + (self.tokens / 4 + 3) * (2 * lanes + 1);
        target.check_loop_budget(
            "attention",
            trips,
            "fewer tokens or a head width that is a multiple of 4",
        )?;
        let params = AttentionParams {
            tokens: word(self.tokens),
            heads: word(self.heads),
            head_dim: word(self.head_dim),
            causal: u32::from(self.causal),
            scale: 1.0 / (self.head_dim as f32).sqrt(),
        };
        let kernel = if vec4 { &VEC4 } else { &SCALAR };
        let wg = kernel.src.workgroup[0] as usize;
        let groups = [
            word(self.tokens.div_ceil(wg)),
            word(self.heads),
            word(self.groups),
        ];
        let bindings = vec![Binding::Value(self.qkv), Binding::Value(self.y)];
        Ok(vec![Launch::new(kernel, params, bindings, groups)])
    }
}
