use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::LayerNorm;
use crate::runtime::options::KernelFamily;

crate::wgsl_params! {
    pub struct LayerNormParams { rows: u32, width: u32, eps: f32 }
}

const SHADER: &str = include_str!("../../../shaders/layer_norm.wgsl");
/// One invocation per row, no barriers: software adapters.
static PER_ROW: Kernel<LayerNormParams> =
    Kernel::new("layer_norm", SHADER, "per_row", [64, 1, 1], false);
/// One workgroup per row with tree reductions: hardware GPUs.
static PER_WORKGROUP: Kernel<LayerNormParams> =
    Kernel::new("layer_norm_wg", SHADER, "per_workgroup", [64, 1, 1], false);

impl GpuOp for LayerNorm {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&PER_ROW.src, &PER_WORKGROUP.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let params = LayerNormParams {
            rows: word(self.rows),
            width: word(self.width),
            eps: self.eps,
        };
        let bindings = vec![
            ("x", Binding::Value(self.x)),
            ("gamma", Binding::Value(self.gamma)),
            ("beta", Binding::Value(self.beta)),
            ("y", Binding::Value(self.y)),
        ];
        let (kernel, invocations) = match target.kernels {
            KernelFamily::Blocked | KernelFamily::Subgroup => (&PER_ROW, self.rows),
            KernelFamily::Tiled => (
                &PER_WORKGROUP,
                self.rows * PER_WORKGROUP.src.workgroup[0] as usize,
            ),
        };
        let grid = target.grid_1d(invocations, kernel.src.workgroup[0]);
        Ok(vec![Launch::new(kernel, params, bindings, grid)])
    }
}
