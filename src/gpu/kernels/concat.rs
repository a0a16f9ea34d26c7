use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::Concat;

crate::wgsl_params! {
    pub struct CopyPartParams {
        count: u32, len: u32, src_stride: u32, src_offset: u32, out_width: u32, dst_offset: u32,
    }
}

static COPY_PART: Kernel<CopyPartParams> = Kernel::new(
    "concat",
    include_str!("../../../shaders/concat.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for Concat {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&COPY_PART.src]
    }

    /// One dispatch per part.
    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        Ok(self
            .parts
            .iter()
            .map(|p| {
                let count = self.groups * p.len;
                let params = CopyPartParams {
                    count: word(count),
                    len: word(p.len),
                    src_stride: word(p.src_stride),
                    src_offset: word(p.src_offset),
                    out_width: word(self.out_width),
                    dst_offset: word(p.dst_offset),
                };
                let bindings = vec![
                    ("src", Binding::Value(p.src)),
                    ("dst", Binding::Value(self.y)),
                ];
                let grid = target.grid_1d(count, COPY_PART.src.workgroup[0]);
                Launch::new(&COPY_PART, params, bindings, grid)
            })
            .collect())
    }
}
