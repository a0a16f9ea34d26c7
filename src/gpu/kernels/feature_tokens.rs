use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::FeatureTokens;

crate::wgsl_params! {
    pub struct FeatureTokensParams { len: u32, features: u32, width: u32 }
}

static FEATURE_TOKENS: Kernel<FeatureTokensParams> = Kernel::new(
    "feature_tokens",
    include_str!("../../../shaders/feature_tokens.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for FeatureTokens {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&FEATURE_TOKENS.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let len = self.rows * self.features * self.width;
        let params = FeatureTokensParams {
            len: word(len),
            features: word(self.features),
            width: word(self.width),
        };
        let bindings = vec![
            ("x", Binding::Value(self.x)),
            ("w", Binding::Value(self.w)),
            ("b", Binding::Value(self.b)),
            ("y", Binding::Value(self.y)),
        ];
        let grid = target.grid_1d(len, FEATURE_TOKENS.src.workgroup[0]);
        Ok(vec![Launch::new(&FEATURE_TOKENS, params, bindings, grid)])
    }
}
