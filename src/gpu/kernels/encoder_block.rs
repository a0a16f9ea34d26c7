use super::{activation_constants, GpuOp};
use crate::error::{Error, Result};
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::{Activation, EncoderBlock, FUSED_BLOCK_LANES};

crate::wgsl_params! {
    pub struct EncoderBlockParams {
        groups: u32, tokens: u32, d: u32, heads: u32, head_dim: u32, mlp: u32,
        causal: u32, eps: f32, scale: f32,
        o_norm1_g: u32, o_norm1_b: u32, o_qkv_w: u32, o_qkv_b: u32, o_proj_w: u32, o_proj_b: u32,
        o_norm2_g: u32, o_norm2_b: u32, o_fc1_w: u32, o_fc1_b: u32, o_fc2_w: u32, o_fc2_b: u32
    }
}

/// One workgroup per sequence, the whole block in workgroup memory.
static ENCODER_BLOCK: Kernel<EncoderBlockParams> = Kernel::new(
    "encoder_block",
    include_str!("../../../shaders/encoder_block.wgsl"),
    "main",
    [FUSED_BLOCK_LANES as u32, 1, 1],
    true,
);

impl GpuOp for EncoderBlock {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&ENCODER_BLOCK.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        target.check_loop_budget(
            "encoder_block",
            EncoderBlock::trips(self.tokens, self.d, self.heads, self.mlp_dim),
            "the unfused ops",
        )?;
        if self.act2 != Activation::None && self.act2 != self.act {
            return Err(Error::Plan(format!(
                "encoder_block: fc2's activation {:?} must be none or fc1's {:?}",
                self.act2, self.act
            )));
        }
        // The kernel reads the weights as vec4: offsets in vec4s.
        let o = self.offsets().map(|v| word(v / 4));
        let params = EncoderBlockParams {
            groups: word(self.groups),
            tokens: word(self.tokens),
            d: word(self.d),
            heads: word(self.heads),
            head_dim: word(self.d / self.heads),
            mlp: word(self.mlp_dim),
            causal: u32::from(self.causal),
            eps: self.eps,
            scale: 1.0 / ((self.d / self.heads) as f32).sqrt(),
            o_norm1_g: o[0],
            o_norm1_b: o[1],
            o_qkv_w: o[2],
            o_qkv_b: o[3],
            o_proj_w: o[4],
            o_proj_b: o[5],
            o_norm2_g: o[6],
            o_norm2_b: o[7],
            o_fc1_w: o[8],
            o_fc1_b: o[9],
            o_fc2_w: o[10],
            o_fc2_b: o[11],
        };
        let bindings = vec![
            ("x", Binding::Value(self.x)),
            ("w", Binding::Value(self.params)),
            ("y", Binding::Value(self.y)),
        ];
        // One workgroup per sequence, folded into two dimensions past the limit.
        let max = target.max_workgroups_per_dim as usize;
        let gx = self.groups.clamp(1, max);
        let groups = [word(gx), word(self.groups.div_ceil(gx)), 1];
        let mut constants = activation_constants(self.act).to_vec();
        if self.act2 != Activation::None {
            constants.push(("FC2_ACT", 1.0));
        }
        Ok(vec![
            Launch::new(&ENCODER_BLOCK, params, bindings, groups).with_constants(&constants)
        ])
    }
}
