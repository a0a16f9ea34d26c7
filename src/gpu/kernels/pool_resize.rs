use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::{MaxPool2d, Resize2d, ResizeMode};

crate::wgsl_params! {
    pub struct MaxPoolParams {
        len: u32, height: u32, width: u32, channels: u32, oh: u32, ow: u32,
        kh: u32, kw: u32, sh: u32, sw: u32, pad_top: u32, pad_left: u32
    }
}

crate::wgsl_params! {
    pub struct ResizeParams { len: u32, height: u32, width: u32, channels: u32, out_h: u32, out_w: u32 }
}

static MAX_POOL: Kernel<MaxPoolParams> = Kernel::new(
    "max_pool2d",
    include_str!("../../../shaders/max_pool2d.wgsl"),
    "main",
    [64, 1, 1],
    false,
);
static NEAREST: Kernel<ResizeParams> = Kernel::new(
    "resize2d_nearest",
    include_str!("../../../shaders/resize2d.wgsl"),
    "nearest",
    [64, 1, 1],
    false,
);
static BILINEAR: Kernel<ResizeParams> = Kernel::new(
    "resize2d_bilinear",
    include_str!("../../../shaders/resize2d.wgsl"),
    "bilinear",
    [64, 1, 1],
    false,
);

impl GpuOp for MaxPool2d {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&MAX_POOL.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let [oh, ow] = self.out_size();
        let [kh, kw] = self.kernel;
        target.check_loop_budget("max_pool2d", kh * (kw + 1), "a smaller window")?;
        let len = self.batch * oh * ow * self.channels;
        let params = MaxPoolParams {
            len: word(len),
            height: word(self.height),
            width: word(self.width),
            channels: word(self.channels),
            oh: word(oh),
            ow: word(ow),
            kh: word(kh),
            kw: word(kw),
            sh: word(self.stride[0]),
            sw: word(self.stride[1]),
            pad_top: word(self.pad[0]),
            pad_left: word(self.pad[1]),
        };
        let bindings = vec![("x", Binding::Value(self.x)), ("y", Binding::Value(self.y))];
        let grid = target.grid_1d(len, MAX_POOL.src.workgroup[0]);
        Ok(vec![Launch::new(&MAX_POOL, params, bindings, grid)])
    }
}

impl GpuOp for Resize2d {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&NEAREST.src, &BILINEAR.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let len = self.batch * self.out[0] * self.out[1] * self.channels;
        let params = ResizeParams {
            len: word(len),
            height: word(self.height),
            width: word(self.width),
            channels: word(self.channels),
            out_h: word(self.out[0]),
            out_w: word(self.out[1]),
        };
        let kernel = match self.mode {
            ResizeMode::Nearest => &NEAREST,
            ResizeMode::Bilinear => &BILINEAR,
        };
        let bindings = vec![("x", Binding::Value(self.x)), ("y", Binding::Value(self.y))];
        let grid = target.grid_1d(len, kernel.src.workgroup[0]);
        Ok(vec![Launch::new(kernel, params, bindings, grid)])
    }
}
