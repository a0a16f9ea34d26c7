use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Patchify;

crate::wgsl_params! {
    pub struct PatchifyParams { rows: u32, frames: u32, height: u32, width: u32, kt: u32, kh: u32, kw: u32 }
}

static PATCHIFY: Kernel<PatchifyParams> = Kernel::new(
    "patchify",
    concat!(
        include_str!("../../../shaders/patchify_common.wgsl"),
        include_str!("../../../shaders/tubelet.wgsl"),
        include_str!("../../../shaders/patchify.wgsl")
    ),
    "main",
    [64, 1, 1],
    false,
);

/// Runs copied as vec4: the tubelet width is a multiple of 4.
static PATCHIFY_VEC4: Kernel<PatchifyParams> = Kernel::new(
    "patchify_vec4",
    concat!(
        include_str!("../../../shaders/patchify_common.wgsl"),
        include_str!("../../../shaders/tubelet.wgsl"),
        include_str!("../../../shaders/patchify_vec4.wgsl")
    ),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for Patchify {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&PATCHIFY.src, &PATCHIFY_VEC4.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let [kt, kh, kw] = self.tubelet;
        // One invocation per run: (token, frame of the tubelet, row of the tubelet).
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
        let bindings = vec![("x", Binding::Value(self.x)), ("y", Binding::Value(self.y))];
        let kernel = if kw.is_multiple_of(4) {
            &PATCHIFY_VEC4
        } else {
            &PATCHIFY
        };
        let grid = target.grid_1d(rows, kernel.src.workgroup[0]);
        Ok(vec![Launch::new(kernel, params, bindings, grid)])
    }
}
