use super::{product, Activation, Need, OpInfo, ValueId};

/// The largest working set of one fused block, in f32: the normalised rows
/// plus the q·k·v or MLP-hidden rows of one sequence (16 KiB, the workgroup
/// memory every WebGPU adapter has).
pub const FUSED_BLOCK_FLOATS: usize = 4096;
/// Loop iterations one invocation of the fused kernel may run (lavapipe
/// stops at 65,535).
pub const FUSED_BLOCK_TRIPS: usize = 60_000;
/// Invocations per sequence in the GPU kernel.
pub const FUSED_BLOCK_LANES: usize = 64;

/// A whole pre-norm encoder block (MODEL.md section 4) as one op, for
/// sequences small enough to live in one workgroup's memory:
/// `x1 = x + proj(attention(qkv(LN1(x))))`, `y = x1 + act2(fc2(act(fc1(LN2(x1)))))`.
/// Small models are dispatch-bound on GPUs (bbox-only: 7 dispatches per
/// block for 0.1 MFLOP); fused, a block is one. The weights are one packed
/// constant, in [`EncoderBlock::parts`] order.
#[derive(Clone, Debug, PartialEq)]
pub struct EncoderBlock {
    /// Input `[groups, tokens, d]`.
    pub x: ValueId,
    /// The packed weights (see [`EncoderBlock::parts`]).
    pub params: ValueId,
    /// Output `[groups, tokens, d]`.
    pub y: ValueId,
    /// Sequences.
    pub groups: usize,
    /// Tokens per sequence.
    pub tokens: usize,
    /// Model width.
    pub d: usize,
    /// Attention heads (d is a multiple).
    pub heads: usize,
    /// MLP width.
    pub mlp_dim: usize,
    /// Token i sees tokens 0..=i only.
    pub causal: bool,
    /// LayerNorm epsilon.
    pub eps: f32,
    /// After fc1.
    pub act: Activation,
    /// After fc2 (`None` for the standard MLP).
    pub act2: Activation,
}

impl EncoderBlock {
    /// The packed weights' parts, `(name, length)` in order: LN1 γ, β; qkv
    /// weight `[3d, d]`, bias; proj weight `[d, d]`, bias; LN2 γ, β; fc1
    /// weight `[mlp, d]`, bias; fc2 weight `[d, mlp]`, bias.
    pub fn parts(d: usize, mlp: usize) -> [(&'static str, usize); 12] {
        [
            ("norm1.weight", d),
            ("norm1.bias", d),
            ("attn.qkv.weight", 3 * d * d),
            ("attn.qkv.bias", 3 * d),
            ("attn.o.weight", d * d),
            ("attn.o.bias", d),
            ("norm2.weight", d),
            ("norm2.bias", d),
            ("mlp.fc1.weight", mlp * d),
            ("mlp.fc1.bias", mlp),
            ("mlp.fc2.weight", d * mlp),
            ("mlp.fc2.bias", d),
        ]
    }

    /// Where each part starts in the packed weights.
    pub fn offsets(&self) -> [usize; 12] {
        let mut at = 0;
        Self::parts(self.d, self.mlp_dim).map(|(_, n)| {
            let o = at;
            at += n;
            o
        })
    }

    /// Elements of the packed weights.
    pub fn params_len(d: usize, mlp: usize) -> usize {
        Self::parts(d, mlp).iter().map(|p| p.1).sum()
    }

    /// Loop iterations of one GPU invocation, an upper bound.
    pub fn trips(tokens: usize, d: usize, heads: usize, mlp: usize) -> usize {
        let lanes = FUSED_BLOCK_LANES;
        let per = |n: usize| n.div_ceil(lanes);
        let dh = d / heads.max(1);
        // In vec4 steps, as the kernel runs them (LayerNorm's sums are scalar).
        let (d4, m4, dh4) = (d.div_ceil(4), mlp.div_ceil(4), dh.div_ceil(4));
        2 * per(tokens) * (2 * d + d4)
            + tokens * per(3 * d4) * (d4 + 1)
            + per(heads * tokens) * (tokens * (3 * dh4 + 2) + 3 * dh4 + 2)
            + tokens * per(d4) * (d4 + 1)
            + tokens * per(m4) * (d4 + 1)
            + tokens * per(d4) * (m4 + 1)
    }

    /// Whether a block of this shape fits the fused op's memory and loop budget.
    pub fn fits(tokens: usize, d: usize, heads: usize, mlp: usize) -> bool {
        // vec4 rows in the GPU kernel: every width a multiple of 4 (so every
        // part of the packed weights starts at a multiple of 4, too).
        heads > 0
            && d.is_multiple_of(heads)
            && d.is_multiple_of(4)
            && mlp.is_multiple_of(4)
            && (d / heads).is_multiple_of(4)
            && tokens * d + tokens * (3 * d).max(mlp) <= FUSED_BLOCK_FLOATS
            && Self::trips(tokens, d, heads, mlp) <= FUSED_BLOCK_TRIPS
    }

    fn len(&self) -> usize {
        self.groups * self.tokens * self.d
    }
}

impl OpInfo for EncoderBlock {
    fn name(&self) -> &'static str {
        "encoder_block"
    }
    fn reads(&self) -> Vec<Need> {
        vec![
            Need::Exactly(self.x, self.len()),
            Need::Exactly(self.params, Self::params_len(self.d, self.mlp_dim)),
        ]
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.len())
    }
    fn flops(&self) -> u64 {
        let rows = self.groups * self.tokens;
        let (d, m) = (self.d, self.mlp_dim);
        2 * product(&[rows, d, 3 * d + d + 2 * m])
            + 4 * product(&[self.groups, self.tokens, self.tokens, d])
    }
    fn check(&self) -> std::result::Result<(), String> {
        if !Self::fits(self.tokens, self.d, self.heads, self.mlp_dim) {
            return Err(format!(
                "a block of {} tokens, width {}, {} heads, MLP {} does not fit the fused op",
                self.tokens, self.d, self.heads, self.mlp_dim
            ));
        }
        Ok(())
    }
}
