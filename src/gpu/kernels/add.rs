use super::unary::LenParams;
use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Add;

static ADD: Kernel<LenParams> = Kernel::new(
    "add",
    include_str!("../../../shaders/add.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for Add {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&ADD.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let grid = target.grid_1d(self.len, ADD.src.workgroup[0]);
        let params = LenParams {
            len: word(self.len),
        };
        let bindings = vec![
            ("a", Binding::Value(self.a)),
            ("b", Binding::Value(self.b)),
            ("y", Binding::Value(self.y)),
        ];
        Ok(vec![Launch::new(&ADD, params, bindings, grid)])
    }
}
