//! The op set. Each op is plain data over value ids; the CPU backend
//! (`crate::cpu`) and the GPU backend (`crate::gpu`) each implement every op,
//! and `tests/` checks that they agree.

pub type ValueId = usize;

/// Activation fused into a linear layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    None,
    /// x·Φ(x), PyTorch `nn.GELU()`.
    GeluErf,
    /// The tanh approximation, PyTorch `nn.GELU("tanh")`, flax `nn.gelu`.
    GeluTanh,
}

impl Activation {
    pub fn code(self) -> u32 {
        match self {
            Activation::None => 0,
            Activation::GeluErf => 1,
            Activation::GeluTanh => 2,
        }
    }
}

/// One contiguous run copied per group: `dst[g·out_width + dst_offset + j] =
/// src[g·src_stride + src_offset + j]` for `j < len`. A `src_stride` of 0
/// broadcasts one vector (a CLS token) to every group.
#[derive(Clone, Debug, PartialEq)]
pub struct CopyPart {
    pub src: ValueId,
    pub src_stride: usize,
    pub src_offset: usize,
    pub len: usize,
    pub dst_offset: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    /// `y[b][m, n] = act(Σ_k x[b][m, k] · w[b][n, k] + bias[n])`: PyTorch's
    /// `[out, in]` weight layout. `batch > 1` is the batched form: each batch
    /// item has its own x and y; `w_shared` makes all items use one weight.
    Linear {
        x: ValueId,
        w: ValueId,
        bias: Option<ValueId>,
        y: ValueId,
        batch: usize,
        m: usize,
        k: usize,
        n: usize,
        w_shared: bool,
        act: Activation,
    },
    /// Multi-head attention over `qkv [groups, tokens, 3·d]` (q, k, v side by
    /// side, head j in columns j·dh..(j+1)·dh of each), giving `[groups, tokens, d]`.
    Attention {
        qkv: ValueId,
        y: ValueId,
        groups: usize,
        tokens: usize,
        heads: usize,
        head_dim: usize,
        causal: bool,
    },
    /// LayerNorm over the last axis, biased variance.
    LayerNorm {
        x: ValueId,
        gamma: ValueId,
        beta: ValueId,
        y: ValueId,
        rows: usize,
        width: usize,
        eps: f32,
    },
    Gelu {
        x: ValueId,
        y: ValueId,
        len: usize,
        tanh: bool,
    },
    /// `y = a + b`, elementwise (residual connections).
    Add {
        a: ValueId,
        b: ValueId,
        y: ValueId,
        len: usize,
    },
    Sigmoid {
        x: ValueId,
        y: ValueId,
        len: usize,
    },
    /// `y[g, p, :] = x[g, p, :] + PE[p, :]`, PE sinusoidal (computed) or a
    /// learned `[tokens, width]` table.
    AddPositions {
        x: ValueId,
        table: Option<ValueId>,
        y: ValueId,
        groups: usize,
        tokens: usize,
        width: usize,
    },
    /// The im2col half of the tubelet embedding: `[B, T, H, W, 3]` into
    /// `[B, nt·nh·nw, 3·kt·kh·kw]` rows (t' slowest; columns in PyTorch
    /// Conv3d weight order c, a, b, e), so a Linear finishes the convolution.
    Patchify {
        x: ValueId,
        y: ValueId,
        batch: usize,
        frames: usize,
        height: usize,
        width: usize,
        tubelet: [usize; 3],
    },
    /// FT-Transformer tokenizer: `y[r, f, :] = x[r, f] · w[f, :] + b[f, :]`.
    FeatureTokens {
        x: ValueId,
        w: ValueId,
        b: ValueId,
        y: ValueId,
        rows: usize,
        features: usize,
        width: usize,
    },
    /// Mean over tokens of `[groups, tokens, width]`, optionally skipping token 0 (CLS).
    MeanPool {
        x: ValueId,
        y: ValueId,
        groups: usize,
        tokens: usize,
        width: usize,
        skip_first: bool,
    },
    /// Strided copies into `y [groups, out_width]`: concatenation along the
    /// token or the feature axis, prepending a CLS token, selecting a token.
    Concat {
        parts: Vec<CopyPart>,
        y: ValueId,
        groups: usize,
        out_width: usize,
    },
    /// The recurrent half of a single-layer LSTM (gate order i, f, g, o; zero
    /// initial state): `xproj [batch, steps, 4h]` already holds
    /// `x·W_ihᵀ + bias`; the output is the last hidden state `[batch, h]`.
    LstmRecurrent {
        xproj: ValueId,
        w_hh: ValueId,
        y: ValueId,
        batch: usize,
        steps: usize,
        hidden: usize,
    },
}

impl Op {
    pub fn kind(&self) -> &'static str {
        match self {
            Op::Linear { .. } => "linear",
            Op::Attention { .. } => "attention",
            Op::LayerNorm { .. } => "layernorm",
            Op::Gelu { .. } => "gelu",
            Op::Add { .. } => "add",
            Op::Sigmoid { .. } => "sigmoid",
            Op::AddPositions { .. } => "positions",
            Op::Patchify { .. } => "patchify",
            Op::FeatureTokens { .. } => "feature_tokens",
            Op::MeanPool { .. } => "mean_pool",
            Op::Concat { .. } => "concat",
            Op::LstmRecurrent { .. } => "lstm",
        }
    }

    /// Values the op reads.
    pub fn inputs(&self) -> Vec<ValueId> {
        match self {
            Op::Linear { x, w, bias, .. } => {
                let mut v = vec![*x, *w];
                v.extend(bias);
                v
            }
            Op::Attention { qkv, .. } => vec![*qkv],
            Op::LayerNorm { x, gamma, beta, .. } => vec![*x, *gamma, *beta],
            Op::Gelu { x, .. } | Op::Sigmoid { x, .. } | Op::MeanPool { x, .. } => vec![*x],
            Op::Patchify { x, .. } => vec![*x],
            Op::Add { a, b, .. } => vec![*a, *b],
            Op::AddPositions { x, table, .. } => {
                let mut v = vec![*x];
                v.extend(table);
                v
            }
            Op::FeatureTokens { x, w, b, .. } => vec![*x, *w, *b],
            Op::Concat { parts, .. } => parts.iter().map(|p| p.src).collect(),
            Op::LstmRecurrent { xproj, w_hh, .. } => vec![*xproj, *w_hh],
        }
    }

    /// The value the op writes.
    pub fn output(&self) -> ValueId {
        match self {
            Op::Linear { y, .. }
            | Op::Attention { y, .. }
            | Op::LayerNorm { y, .. }
            | Op::Gelu { y, .. }
            | Op::Add { y, .. }
            | Op::Sigmoid { y, .. }
            | Op::AddPositions { y, .. }
            | Op::Patchify { y, .. }
            | Op::FeatureTokens { y, .. }
            | Op::MeanPool { y, .. }
            | Op::Concat { y, .. }
            | Op::LstmRecurrent { y, .. } => *y,
        }
    }

    /// Floating-point operations (a multiply-add counts 2).
    pub fn flops(&self) -> u64 {
        let f = match self {
            Op::Linear { batch, m, k, n, .. } => 2 * batch * m * k * n,
            Op::Attention {
                groups,
                tokens,
                heads,
                head_dim,
                ..
            } => 4 * groups * heads * tokens * tokens * head_dim,
            Op::LayerNorm { rows, width, .. } => 8 * rows * width,
            Op::Gelu { len, .. } | Op::Sigmoid { len, .. } => 8 * len,
            Op::Add { len, .. } => *len,
            Op::AddPositions {
                groups,
                tokens,
                width,
                ..
            } => groups * tokens * width,
            Op::Patchify { .. } | Op::Concat { .. } => 0,
            Op::FeatureTokens {
                rows,
                features,
                width,
                ..
            } => 2 * rows * features * width,
            Op::MeanPool {
                groups,
                tokens,
                width,
                ..
            } => groups * tokens * width,
            Op::LstmRecurrent {
                batch,
                steps,
                hidden,
                ..
            } => batch * steps * (8 * hidden * hidden + 12 * hidden),
        };
        f as u64
    }
}
