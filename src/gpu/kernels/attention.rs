use super::GpuOp;
use crate::error::{Error, Result};
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Attention;
use crate::runtime::options::KernelFamily;

crate::wgsl_params! {
    pub struct AttentionParams { tokens: u32, heads: u32, head_dim: u32, causal: u32, scale: f32 }
}

/// A vec4 attention kernel of `$shader` with q and acc sized to `$dh4` vec4
/// (see attention.wgsl), in workgroups of `$width`.
macro_rules! vec4_kernel {
    ($name:ident, $key:literal, $shader:literal, $dh4:literal, $width:literal) => {
        static $name: Kernel<AttentionParams> = Kernel::new(
            $key,
            concat!(
                "const HEAD_VEC4: u32 = ",
                $dh4,
                "u;\n",
                include_str!("../../../shaders/attention_common.wgsl"),
                include_str!(concat!("../../../shaders/", $shader))
            ),
            "main",
            [$width, 1, 1],
            false,
        );
    };
}
// Head channels as vec4: head_dim a multiple of 4, at most 128.
vec4_kernel!(VEC4, "attention", "attention.wgsl", 32, 64);
// The same kernel sized to the head exactly, for the common widths 16, 32,
// 48 and 64 (constant bounds keep q and acc in registers).
vec4_kernel!(VEC4_16, "attention_dh16", "attention.wgsl", 4, 64);
vec4_kernel!(VEC4_32, "attention_dh32", "attention.wgsl", 8, 64);
vec4_kernel!(VEC4_48, "attention_dh48", "attention.wgsl", 12, 64);
vec4_kernel!(VEC4_64, "attention_dh64", "attention.wgsl", 16, 64);
// Keys shared across an 8-lane subgroup (software adapters: lavapipe), for
// the same widths. One subgroup per workgroup: 49 tokens (7×7 patches) fill
// 56 lanes, not 64 (measured 5 % faster on small-multimodal).
vec4_kernel!(
    SUBGROUP_16,
    "attention_subgroup_dh16",
    "attention_subgroup.wgsl",
    4,
    8
);
vec4_kernel!(
    SUBGROUP_32,
    "attention_subgroup_dh32",
    "attention_subgroup.wgsl",
    8,
    8
);
vec4_kernel!(
    SUBGROUP_48,
    "attention_subgroup_dh48",
    "attention_subgroup.wgsl",
    12,
    8
);
vec4_kernel!(
    SUBGROUP_64,
    "attention_subgroup_dh64",
    "attention_subgroup.wgsl",
    16,
    8
);

static SCALAR: Kernel<AttentionParams> = Kernel::new(
    "attention_scalar",
    concat!(
        include_str!("../../../shaders/attention_common.wgsl"),
        include_str!("../../../shaders/attention_scalar.wgsl")
    ),
    "main",
    [64, 1, 1],
    false,
);

/// The kernels keep a head's q and accumulator in private arrays of this size.
const MAX_HEAD_DIM: usize = 128;

impl GpuOp for Attention {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![
            &VEC4.src,
            &VEC4_16.src,
            &VEC4_32.src,
            &VEC4_48.src,
            &VEC4_64.src,
            &SUBGROUP_16.src,
            &SUBGROUP_32.src,
            &SUBGROUP_48.src,
            &SUBGROUP_64.src,
            &SCALAR.src,
        ]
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
        // The shared-key kernels belong to the subgroup kernel family
        // (`--kernels subgroup`, lavapipe's default).
        let shared = if target.kernels == KernelFamily::Subgroup && target.subgroup8 && vec4 {
            match self.head_dim {
                16 => Some(&SUBGROUP_16),
                32 => Some(&SUBGROUP_32),
                48 => Some(&SUBGROUP_48),
                64 => Some(&SUBGROUP_64),
                _ => None,
            }
        } else {
            None
        };
        // Loop trips per invocation: q load, key blocks (4 keys, ≤3 single
        // keys; or 8 shared keys), store.
        let trips = match shared {
            Some(_) => 2 * lanes + self.tokens.div_ceil(8) * (3 * lanes + 1),
            None => 2 * lanes + (self.tokens / 4 + 3) * (2 * lanes + 1),
        };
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
        let kernel = match (vec4, self.head_dim) {
            _ if shared.is_some() => shared.unwrap_or(&VEC4),
            (false, _) => &SCALAR,
            (true, 16) => &VEC4_16,
            (true, 32) => &VEC4_32,
            (true, 48) => &VEC4_48,
            (true, 64) => &VEC4_64,
            (true, _) => &VEC4,
        };
        let wg = kernel.src.workgroup[0] as usize;
        let groups = [
            word(self.tokens.div_ceil(wg)),
            word(self.heads),
            word(self.groups),
        ];
        let bindings = vec![
            ("qkv", Binding::Value(self.qkv)),
            ("y", Binding::Value(self.y)),
        ];
        // The head width as a pipeline constant (one pipeline per width).
        let width = (if vec4 { "DH4" } else { "DH" }, lanes as f64);
        Ok(vec![
            Launch::new(kernel, params, bindings, groups).with_constants(&[width])
        ])
    }
}
