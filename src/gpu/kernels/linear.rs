use super::GpuOp;
use crate::error::{Error, Result};
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::{Activation, Linear};
use crate::runtime::options::KernelFamily;

crate::wgsl_params! {
    pub struct LinearParams { m: u32, k: u32, n: u32, has_bias: u32, has_residual: u32, eps: f32 }
}

/// A kernel and its twin that multiplies in f16 (`Arith`, shaders/arith.wgsl),
/// indexed by [`precision`].
macro_rules! twins {
    ($name:literal, $body:expr, $workgroup:expr) => {
        [
            Kernel::new($name, $body, "main", $workgroup, true),
            Kernel::new(concat!($name, "_f16"), $body, "main", $workgroup, true).in_f16(),
        ]
    };
}
type Twins = [Kernel<LinearParams>; 2];

/// 4×4 outputs per invocation from storage, no workgroup memory: software adapters.
static BLOCKED: Twins = twins!(
    "linear_blocked",
    concat!(
        include_str!("../../../shaders/linear_common.wgsl"),
        include_str!("../../../shaders/linear_norm.wgsl"),
        include_str!("../../../shaders/linear_blocked.wgsl")
    ),
    [8, 8, 1]
);
/// 64×64 tiles in workgroup memory: hardware GPUs.
static TILED: Twins = twins!(
    "linear_tiled",
    concat!(
        include_str!("../../../shaders/linear_common.wgsl"),
        include_str!("../../../shaders/linear_tiled.wgsl")
    ),
    [16, 16, 1]
);
/// 2 rows × 8 columns per lane, w rows shared by subgroupBroadcast: 8-lane
/// subgroups. A workgroup covers 8 columns × twice its width in rows; the
/// narrower ones waste fewer rows on small batches ([`subgroup_rows`]).
macro_rules! subgroup_kernel {
    ($name:ident, $key:literal, $width:literal) => {
        static $name: Twins = twins!(
            $key,
            concat!(
                include_str!("../../../shaders/linear_common.wgsl"),
                include_str!("../../../shaders/linear_norm.wgsl"),
                include_str!("../../../shaders/subgroup_2x8.wgsl"),
                include_str!("../../../shaders/linear_subgroup.wgsl")
            ),
            [$width, 1, 1]
        );
    };
}
subgroup_kernel!(SUBGROUP, "linear_subgroup", 64);
subgroup_kernel!(SUBGROUP_32, "linear_subgroup_32", 32);
subgroup_kernel!(SUBGROUP_16, "linear_subgroup_16", 16);

/// The index of [`Twins`] a target runs: 1 where it multiplies in f16.
fn precision(target: &Target) -> usize {
    usize::from(target.f16_arithmetic)
}

/// The rows a subgroup-kernel workgroup covers for `m` rows: of 128, 64 and
/// 32 (workgroups of 64, 32 and 16 invocations), the one that pads `m` the
/// least, the largest on a tie (fewer workgroups). At batch 1 a spatial
/// encoder has 392 rows: 448 computed in tiles of 64, 512 in tiles of 128.
pub(crate) fn subgroup_rows(m: usize) -> usize {
    [128, 64, 32]
        .into_iter()
        .min_by_key(|&t| (m.div_ceil(t) * t, usize::MAX - t))
        .unwrap_or(128)
}
/// Rows below which the subgroup variant runs the blocked kernel (bbox-only
/// at batch 1 has 15; measured on lavapipe, README).
const SUBGROUP_MIN_ROWS: usize = 64;
/// One output per invocation, scalar loads: K not a multiple of 4.
static SMALL: Kernel<LinearParams> = Kernel::new(
    "linear_small",
    include_str!("../../../shaders/linear_small.wgsl"),
    "main",
    [8, 8, 1],
    true,
);

/// The `override` flags of shaders/activation.wgsl that select `act`.
pub fn activation_constants(act: Activation) -> &'static [(&'static str, f64)] {
    match act {
        Activation::None => &[],
        Activation::GeluErf => &[("GELU", 1.0)],
        Activation::GeluTanh => &[("GELU", 1.0), ("GELU_TANH", 1.0)],
    }
}

impl GpuOp for Linear {
    fn kernels() -> Vec<&'static KernelSource> {
        let twins = [&BLOCKED, &TILED, &SUBGROUP, &SUBGROUP_32, &SUBGROUP_16];
        let mut all: Vec<&'static KernelSource> = twins
            .iter()
            .flat_map(|t| t.iter().map(|k| &k.src))
            .collect();
        all.push(&SMALL.src);
        all
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        if target.kernels == KernelFamily::Subgroup && !target.subgroup8 {
            return Err(Error::Plan(
                "the subgroup linear kernel needs an adapter whose subgroups are exactly 8 lanes \
                 wide (lavapipe); set PlanOptions::kernels to blocked or tiled"
                    .into(),
            ));
        }
        // Outputs per workgroup along n and m, and whether the kernel folds
        // a LayerNorm in (and binds its colsum): the blocked and subgroup
        // ones; elsewhere the LayerNorm runs first, into scratch.
        // Where K is not a multiple of 4 the scalar kernel runs, in f32.
        let f = precision(target);
        let (kernel, tile, folds) = if !self.k.is_multiple_of(4) {
            (&SMALL, [8, 8], false)
        } else {
            match target.kernels {
                KernelFamily::Blocked => (&BLOCKED[f], [32, 32], true),
                KernelFamily::Tiled => (&TILED[f], [64, 64], false),
                // 8 columns × 2 rows per invocation. Below 64 rows most of
                // its lanes would idle: the blocked kernel.
                KernelFamily::Subgroup if self.m >= SUBGROUP_MIN_ROWS => {
                    match subgroup_rows(self.m) {
                        32 => (&SUBGROUP_16[f], [8, 32], true),
                        64 => (&SUBGROUP_32[f], [8, 64], true),
                        _ => (&SUBGROUP[f], [8, 128], true),
                    }
                }
                KernelFamily::Subgroup => (&BLOCKED[f], [32, 32], true),
            }
        };
        if let (Some(norm), false) = (self.norm, folds) {
            return self.standardise_first(norm, target);
        }
        let params = LinearParams {
            m: word(self.m),
            k: word(self.k),
            n: word(self.n),
            has_bias: u32::from(self.bias.is_some()),
            has_residual: u32::from(self.residual.is_some()),
            eps: self.norm.map_or(0.0, |n| n.eps),
        };
        let bias = self.bias.map_or(Binding::Zeros, Binding::Value);
        let mut bindings = vec![
            ("x", Binding::Value(self.x)),
            ("w", Binding::Value(self.w)),
            ("bias", bias),
            ("y", Binding::Value(self.y)),
            (
                "residual",
                self.residual.map_or(Binding::Zeros, Binding::Value),
            ),
        ];
        let mut constants = activation_constants(self.act).to_vec();
        if folds {
            let colsum = self
                .norm
                .map_or(Binding::Zeros, |n| Binding::Value(n.colsum));
            bindings.push(("colsum", colsum));
            if self.norm.is_some() {
                constants.push(("NORM", 1.0));
            }
        }
        let groups = [
            word(self.n.div_ceil(tile[0])),
            word(self.m.div_ceil(tile[1])),
            1,
        ];
        let launch = Launch::new(kernel, params, bindings, groups).with_constants(&constants);
        // Every kernel but the scalar one reads w through load_w.
        Ok(vec![if std::ptr::eq(kernel, &SMALL) {
            launch
        } else {
            launch.with_f16_weight(self.w)
        }])
    }
}

/// Stands for the standardised rows in the two-launch path, rebound to scratch.
const STANDARD: usize = usize::MAX;
/// Stands for the absent scale and shift of that LayerNorm.
const NO_AFFINE: usize = usize::MAX - 1;

impl Linear {
    /// The kernels that do not fold a LayerNorm: x's rows standardised into
    /// scratch by the LayerNorm kernel (without its scale and shift), then
    /// this layer over them.
    fn standardise_first(&self, norm: crate::ops::RowNorm, target: &Target) -> Result<Vec<Launch>> {
        let standard = crate::ops::LayerNorm {
            x: self.x,
            gamma: NO_AFFINE,
            beta: NO_AFFINE,
            y: STANDARD,
            rows: self.m,
            width: self.k,
            eps: norm.eps,
        };
        let plain = Linear {
            x: STANDARD,
            norm: None,
            ..self.clone()
        };
        let scratch = Binding::Scratch(self.m * self.k);
        let mut out: Vec<Launch> = standard
            .launches(target)?
            .into_iter()
            .map(|l| {
                let mut l = l.rebind(NO_AFFINE, Binding::Zeros);
                l.constants.push(("AFFINE", 0.0));
                l
            })
            .collect();
        out.extend(plain.launches(target)?);
        Ok(out
            .into_iter()
            .map(|l| l.rebind(STANDARD, scratch))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::subgroup_rows;

    #[test]
    fn subgroup_rows_pads_least_and_prefers_wide_tiles() {
        assert_eq!(subgroup_rows(392), 32); // 416 rows, not 448 or 512
        assert_eq!(subgroup_rows(192), 64); // 192 either way: the wider
        assert_eq!(subgroup_rows(256), 128);
        assert_eq!(subgroup_rows(12_544), 128);
        assert_eq!(subgroup_rows(65), 32);
    }
}
