use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Patchify;

crate::wgsl_params! {
    pub struct PatchifyParams { rows: u32, frames: u32, height: u32, width: u32, kt: u32, kh: u32, kw: u32 }
}

static PATCHIFY: Kernel<PatchifyParams> = Kernel::new(
    "patchify",
    include_str!("../../../shaders/patchify.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for Patchify {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&PATCHIFY.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let [kt, kh, kw] = self.tubelet;
        // One invocation per (token, frame of the tubelet, row of the tubelet).
        let rows = self.len() / (3 * kw);
        let params = PatchifyParams {
            rows: word(rows),
            frames: word(self.frames),
            height: word(self.height),
            width: word(self.width),
            kt: word(kt),
            kh: word(kh),
            kw: word(kw),
        };
        let bindings = vec![Binding::Value(self.x), Binding::Value(self.y)];
        let grid = target.grid_1d(rows, PATCHIFY.src.workgroup[0]);
        Ok(vec![Launch::new(&PATCHIFY, params, bindings, grid)])
    }
}
