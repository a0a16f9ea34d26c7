use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::CropResize;

crate::wgsl_params! {
    pub struct CropResizeParams { height: u32, width: u32, crops: u32, size: u32 }
}

/// One invocation per output pixel and crop.
static CROP_RESIZE: Kernel<CropResizeParams> = Kernel::new(
    "crop_resize",
    include_str!("../../../shaders/crop_resize.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for CropResize {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&CROP_RESIZE.src]
    }

    fn launches(&self, _: &Target) -> Result<Vec<Launch>> {
        let params = CropResizeParams {
            height: word(self.height),
            width: word(self.width),
            crops: word(self.crops),
            size: word(self.size),
        };
        let bindings = vec![
            ("frames", Binding::Value(self.frames)),
            ("table", Binding::Value(self.table)),
            ("y", Binding::Value(self.y)),
        ];
        let pixels = self.size * self.size;
        let groups = [
            word(pixels.div_ceil(CROP_RESIZE.src.workgroup[0] as usize)),
            word(self.crops),
            1,
        ];
        Ok(vec![Launch::new(&CROP_RESIZE, params, bindings, groups)])
    }
}
