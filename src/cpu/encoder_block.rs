//! The fused encoder block on the CPU: the block's ops one after another,
//! each by the same function its own op uses (LayerNorm, the GEMM linear,
//! the GEMM attention), so the fused op computes what the unfused ops do.

use super::attention::attention_gemm;
use super::layer_norm::layernorm;
use super::linear::linear_gemm;
use super::{CpuOp, Values};
use crate::ops::{Activation, EncoderBlock};

impl CpuOp for EncoderBlock {
    fn run_cpu(&self, v: &Values, y: &mut [f32]) {
        let (x, p) = (v.get(self.x), v.get(self.params));
        let o = self.offsets();
        let part = |i: usize| {
            let n = EncoderBlock::parts(self.d, self.mlp_dim)[i].1;
            &p[o[i]..o[i] + n]
        };
        let (d, m) = (self.d, self.mlp_dim);
        let rows = self.groups * self.tokens;
        let mut h = vec![0.0; rows * d];
        layernorm(x, part(0), part(1), &mut h, d, self.eps);
        let mut qkv = vec![0.0; rows * 3 * d];
        linear_gemm(
            &h,
            part(2),
            Some(part(3)),
            &mut qkv,
            rows,
            d,
            3 * d,
            Activation::None,
        );
        let mut att = vec![0.0; rows * d];
        attention_gemm(
            &qkv,
            &mut att,
            self.groups,
            self.tokens,
            self.heads,
            d / self.heads,
            self.causal,
        );
        let mut x1 = vec![0.0; rows * d];
        linear_gemm(
            &att,
            part(4),
            Some(part(5)),
            &mut x1,
            rows,
            d,
            d,
            Activation::None,
        );
        x1.iter_mut().zip(x).for_each(|(a, b)| *a += b);
        layernorm(&x1, part(6), part(7), &mut h, d, self.eps);
        let mut f = vec![0.0; rows * m];
        linear_gemm(&h, part(8), Some(part(9)), &mut f, rows, d, m, self.act);
        linear_gemm(&f, part(10), Some(part(11)), y, rows, m, d, self.act2);
        y.iter_mut().zip(&x1).for_each(|(a, b)| *a += b);
    }
}
