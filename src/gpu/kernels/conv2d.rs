use super::GpuOp;
use crate::error::{Error, Result};
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::{Conv2d, ConvActivation};
use crate::runtime::options::ConvKernel;

crate::wgsl_params! {
    pub struct Conv2dParams {
        len: u32, height: u32, width: u32, cin: u32, cout: u32, oh: u32, ow: u32,
        kh: u32, kw: u32, sh: u32, sw: u32, pad_top: u32, pad_left: u32, groups: u32,
        has_bias: u32, slope: f32
    }
}

crate::wgsl_params! {
    pub struct Conv2dBlockedParams {
        m: u32, height: u32, width: u32, cin: u32, cout: u32, oh: u32, ow: u32,
        kh: u32, kw: u32, sh: u32, sw: u32, pad_top: u32, pad_left: u32,
        has_bias: u32, slope: f32
    }
}

/// 4 pixels × 4 channels per invocation, vec4 loads (implicit GEMM):
/// ungrouped convolutions with cin a multiple of 4.
static CONV2D_BLOCKED: Kernel<Conv2dBlockedParams> = Kernel::new(
    "conv2d_blocked",
    concat!(
        include_str!("../../../shaders/conv_act.wgsl"),
        include_str!("../../../shaders/conv2d_common.wgsl"),
        include_str!("../../../shaders/conv2d_blocked.wgsl")
    ),
    "main",
    [8, 8, 1],
    false,
);

/// 2 pixels × 8 channels per invocation, the filters shared across an
/// 8-lane subgroup: software adapters with 8-lane subgroups (lavapipe).
static CONV2D_SUBGROUP: Kernel<Conv2dBlockedParams> = Kernel::new(
    "conv2d_subgroup",
    concat!(
        include_str!("../../../shaders/conv_act.wgsl"),
        include_str!("../../../shaders/conv2d_common.wgsl"),
        include_str!("../../../shaders/subgroup_2x8.wgsl"),
        include_str!("../../../shaders/conv2d_subgroup.wgsl")
    ),
    "main",
    [64, 1, 1],
    false,
);

/// Output pixels below which the subgroup kernel's 128-pixel tile would
/// mostly idle (the blocked kernel then).
const SUBGROUP_MIN_PIXELS: usize = 64;

/// One invocation per output value (direct convolution).
static CONV2D: Kernel<Conv2dParams> = Kernel::new(
    "conv2d",
    concat!(
        include_str!("../../../shaders/conv_act.wgsl"),
        include_str!("../../../shaders/conv2d.wgsl")
    ),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for Conv2d {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&CONV2D.src, &CONV2D_BLOCKED.src, &CONV2D_SUBGROUP.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let [oh, ow] = self.out_size();
        let [kh, kw] = self.kernel;
        let [sh, sw] = self.stride;
        // Loop trips per invocation: every (ky, kx) row of cin/groups products.
        target.check_loop_budget(
            "conv2d",
            kh * kw * (self.group_cin() + 1),
            "fewer input channels per group",
        )?;
        let len = self.batch * oh * ow * self.cout;
        let (code, slope) = match self.act {
            ConvActivation::None => (0.0, 0.0),
            ConvActivation::Relu => (1.0, 0.0),
            ConvActivation::LeakyRelu(s) => (2.0, s),
            ConvActivation::Silu => (3.0, 0.0),
            ConvActivation::Relu6 => (4.0, 0.0),
        };
        let bindings = vec![
            ("x", Binding::Value(self.x)),
            ("w", Binding::Value(self.w)),
            ("bias", self.bias.map_or(Binding::Zeros, Binding::Value)),
            ("y", Binding::Value(self.y)),
        ];
        let blocked = self.groups == 1 && self.cin.is_multiple_of(4);
        if blocked && target.conv != ConvKernel::Direct {
            return self.implicit_gemm(target, bindings, code, slope);
        }
        let params = Conv2dParams {
            len: word(len),
            height: word(self.height),
            width: word(self.width),
            cin: word(self.cin),
            cout: word(self.cout),
            oh: word(oh),
            ow: word(ow),
            kh: word(kh),
            kw: word(kw),
            sh: word(sh),
            sw: word(sw),
            pad_top: word(self.pad[0]),
            pad_left: word(self.pad[1]),
            groups: word(self.groups),
            has_bias: u32::from(self.bias.is_some()),
            slope,
        };
        let grid = target.grid_1d(len, CONV2D.src.workgroup[0]);
        Ok(vec![
            Launch::new(&CONV2D, params, bindings, grid).with_constants(&[("CONV_ACT", code)])
        ])
    }
}

impl Conv2d {
    /// The implicit-GEMM kernels (ungrouped, cin a multiple of 4): the
    /// subgroup one where the target asks for it and the layer is large
    /// enough, else the blocked one.
    fn implicit_gemm(
        &self,
        target: &Target,
        bindings: Vec<(&'static str, Binding)>,
        code: f64,
        slope: f32,
    ) -> Result<Vec<Launch>> {
        let [oh, ow] = self.out_size();
        let m = self.batch * oh * ow;
        let params = Conv2dBlockedParams {
            m: word(m),
            height: word(self.height),
            width: word(self.width),
            cin: word(self.cin),
            cout: word(self.cout),
            oh: word(oh),
            ow: word(ow),
            kh: word(self.kernel[0]),
            kw: word(self.kernel[1]),
            sh: word(self.stride[0]),
            sw: word(self.stride[1]),
            pad_top: word(self.pad[0]),
            pad_left: word(self.pad[1]),
            has_bias: u32::from(self.bias.is_some()),
            slope,
        };
        // Small layers waste most of a subgroup tile's lanes: blocked there.
        if target.conv == ConvKernel::Subgroup && m >= SUBGROUP_MIN_PIXELS {
            if !target.subgroup8 {
                return Err(Error::Plan(
                    "the subgroup conv kernel needs 8-lane subgroups (lavapipe); \
                     set PlanOptions::conv to blocked"
                        .into(),
                ));
            }
            let groups = [word(self.cout.div_ceil(8)), word(m.div_ceil(128)), 1];
            let l = Launch::new(&CONV2D_SUBGROUP, params, bindings, groups);
            return Ok(vec![l.with_constants(&[("CONV_ACT", code)])]);
        }
        // 8×8 invocations of 4×4 outputs: 32 channels × 32 pixels per group.
        let groups = [word(self.cout.div_ceil(32)), word(m.div_ceil(32)), 1];
        let l = Launch::new(&CONV2D_BLOCKED, params, bindings, groups);
        Ok(vec![l.with_constants(&[("CONV_ACT", code)])])
    }
}
