use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::{Activation, Linear, PatchEmbed};
use crate::runtime::options::KernelFamily;

crate::wgsl_params! {
    /// LinearParams' fields first (linear_common.wgsl's store reads them), then the clip.
    pub struct PatchEmbedParams {
        m: u32, k: u32, n: u32, has_bias: u32, has_residual: u32,
        frames: u32, height: u32, width: u32, kt: u32, kh: u32, kw: u32
    }
}

/// Tubelets read in place, weights shared across an 8-lane subgroup; as
/// the linear layer's, in three widths (`linear::subgroup_rows`).
macro_rules! subgroup_kernel {
    ($name:ident, $key:literal, $width:literal) => {
        static $name: Kernel<PatchEmbedParams> = Kernel::new(
            $key,
            concat!(
                include_str!("../../../shaders/linear_common.wgsl"),
                include_str!("../../../shaders/subgroup_2x8.wgsl"),
                include_str!("../../../shaders/tubelet.wgsl"),
                include_str!("../../../shaders/patch_embed_subgroup.wgsl")
            ),
            "main",
            [$width, 1, 1],
            true,
        );
    };
}
subgroup_kernel!(SUBGROUP, "patch_embed_subgroup", 64);
subgroup_kernel!(SUBGROUP_32, "patch_embed_subgroup_32", 32);
subgroup_kernel!(SUBGROUP_16, "patch_embed_subgroup_16", 16);

/// Stands for the patches in the two-launch path, rebound to scratch.
const PATCHES: usize = usize::MAX;

impl GpuOp for PatchEmbed {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&SUBGROUP.src, &SUBGROUP_32.src, &SUBGROUP_16.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let (rows, cols) = (self.rows(), self.cols());
        let [kt, kh, kw] = self.tubelet;
        if target.kernels == KernelFamily::Subgroup && target.subgroup8 && kw.is_multiple_of(4) {
            let params = PatchEmbedParams {
                m: word(rows),
                k: word(cols),
                n: word(self.d),
                has_bias: u32::from(self.bias.is_some()),
                has_residual: 0,
                frames: word(self.frames),
                height: word(self.height),
                width: word(self.width),
                kt: word(kt),
                kh: word(kh),
                kw: word(kw),
            };
            let bindings = vec![
                ("x", Binding::Value(self.x)),
                ("w", Binding::Value(self.w)),
                ("bias", self.bias.map_or(Binding::Zeros, Binding::Value)),
                ("y", Binding::Value(self.y)),
                ("residual", Binding::Zeros),
            ];
            let tile = super::linear::subgroup_rows(rows);
            let kernel = match tile {
                32 => &SUBGROUP_16,
                64 => &SUBGROUP_32,
                _ => &SUBGROUP,
            };
            let groups = [word(self.d.div_ceil(8)), word(rows.div_ceil(tile)), 1];
            return Ok(vec![
                Launch::new(kernel, params, bindings, groups).with_f16_weight(self.w)
            ]);
        }
        // Elsewhere: the patches into scratch, then the target's linear kernel.
        let scratch = Binding::Scratch(rows * cols);
        let linear = Linear {
            x: PATCHES,
            w: self.w,
            bias: self.bias,
            y: self.y,
            m: rows,
            k: cols,
            n: self.d,
            act: Activation::None,
            residual: None,
            norm: None,
        };
        let mut out: Vec<Launch> = self.patchify(PATCHES).launches(target)?;
        out.extend(linear.launches(target)?);
        Ok(out
            .into_iter()
            .map(|l| l.rebind(PATCHES, scratch))
            .collect())
    }
}
