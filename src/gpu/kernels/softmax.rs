use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Softmax;

crate::wgsl_params! {
    pub struct SoftmaxParams { rows: u32, width: u32 }
}

static SOFTMAX: Kernel<SoftmaxParams> = Kernel::new(
    "softmax",
    include_str!("../../../shaders/softmax.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for Softmax {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&SOFTMAX.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        target.check_loop_budget("softmax", 3 * self.width, "shorter rows")?;
        let params = SoftmaxParams {
            rows: word(self.rows),
            width: word(self.width),
        };
        let bindings = vec![("x", Binding::Value(self.x)), ("y", Binding::Value(self.y))];
        let grid = target.grid_1d(self.rows, SOFTMAX.src.workgroup[0]);
        Ok(vec![Launch::new(&SOFTMAX, params, bindings, grid)])
    }
}
