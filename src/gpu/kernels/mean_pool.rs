use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::MeanPool;

crate::wgsl_params! {
    pub struct MeanPoolParams { len: u32, tokens: u32, width: u32, skip_first: u32 }
}

static MEAN_POOL: Kernel<MeanPoolParams> = Kernel::new(
    "mean_pool",
    include_str!("../../../shaders/mean_pool.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for MeanPool {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&MEAN_POOL.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let len = self.groups * self.width;
        let params = MeanPoolParams {
            len: word(len),
            tokens: word(self.tokens),
            width: word(self.width),
            skip_first: u32::from(self.skip_first),
        };
        let bindings = vec![("x", Binding::Value(self.x)), ("y", Binding::Value(self.y))];
        let grid = target.grid_1d(len, MEAN_POOL.src.workgroup[0]);
        Ok(vec![Launch::new(&MEAN_POOL, params, bindings, grid)])
    }
}
