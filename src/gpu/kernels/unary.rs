use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::{Unary, UnaryFn};

crate::wgsl_params! {
    pub struct LenParams { len: u32 }
}

const SHADER: &str = include_str!("../../../shaders/unary.wgsl");
static GELU_ERF: Kernel<LenParams> =
    Kernel::new("unary_gelu_erf", SHADER, "gelu_erf_main", [64, 1, 1], true);
static GELU_TANH: Kernel<LenParams> = Kernel::new(
    "unary_gelu_tanh",
    SHADER,
    "gelu_tanh_main",
    [64, 1, 1],
    true,
);
static SIGMOID: Kernel<LenParams> =
    Kernel::new("unary_sigmoid", SHADER, "sigmoid_main", [64, 1, 1], true);

impl GpuOp for Unary {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&GELU_ERF.src, &GELU_TANH.src, &SIGMOID.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let kernel = match self.f {
            UnaryFn::GeluErf => &GELU_ERF,
            UnaryFn::GeluTanh => &GELU_TANH,
            UnaryFn::Sigmoid => &SIGMOID,
        };
        let grid = target.grid_1d(self.len, kernel.src.workgroup[0]);
        let params = LenParams {
            len: word(self.len),
        };
        let bindings = vec![("x", Binding::Value(self.x)), ("y", Binding::Value(self.y))];
        Ok(vec![Launch::new(kernel, params, bindings, grid)])
    }
}
