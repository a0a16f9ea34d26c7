use super::{product, Need, OpInfo, ValueId};

/// Activation fused into a linear layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// None.
    None,
    /// x·Φ(x), PyTorch `nn.GELU()`.
    GeluErf,
    /// The tanh approximation, PyTorch `nn.GELU("tanh")`, flax `nn.gelu`.
    GeluTanh,
}

/// `y [m, n] = act(x [m, k] · w [n, k]ᵀ + bias [n]) + residual [m, n]`:
/// PyTorch's `[out, in]` weight layout; the residual sum of an encoder block
/// fused in (one pass over y instead of two, one dispatch fewer). With
/// `norm`, x's rows are standardised first: the LayerNorm before it, its
/// scale and shift folded into `w` and `bias` ([`RowNorm::fold`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    /// Input `[m, k]`.
    pub x: ValueId,
    /// Weight `[n, k]` (PyTorch layout).
    pub w: ValueId,
    /// Bias `[n]`, if any.
    pub bias: Option<ValueId>,
    /// Output `[m, n]`.
    pub y: ValueId,
    /// Rows.
    pub m: usize,
    /// Input width.
    pub k: usize,
    /// Output width.
    pub n: usize,
    /// Applied after the bias.
    pub act: Activation,
    /// `[m, n]` added after the activation, if any.
    pub residual: Option<ValueId>,
    /// Standardise x's rows before the product, if set.
    pub norm: Option<RowNorm>,
}

/// A LayerNorm folded into the linear layer after it. For
/// `LN(x) = std(x)·γ + β` with `std(x) = (x − mean) / sqrt(var + eps)`
/// (biased variance, per row), `LN(x)·wᵀ + b = std(x)·w'ᵀ + b'` with
/// `w' = w·diag(γ)` and `b' = b + w·β`. The op computes the right side.
/// `colsum [n]` holds `Σ_k w'[n, k]`: kernels that accumulate `x·w'ᵀ` and
/// the row statistics in one pass finish with
/// `(x·w'ᵀ − mean·colsum) / sqrt(var + eps)`, so x is read once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowNorm {
    /// `[n]`, the row sums of the folded weight.
    pub colsum: ValueId,
    /// The LayerNorm's epsilon.
    pub eps: f32,
}

/// `w' [n, k]`, `b' [n]` and `colsum [n]` of [`RowNorm::fold`].
pub type Folded = (Vec<f32>, Vec<f32>, Vec<f32>);

impl RowNorm {
    /// Folds LayerNorm `gamma`, `beta` (`[k]`) into `w [n, k]` and `bias
    /// [n]` (zeros when absent); computed in f64, each result rounded once.
    pub fn fold(w: &[f32], bias: Option<&[f32]>, gamma: &[f32], beta: &[f32]) -> Folded {
        let k = gamma.len();
        let n = w.len() / k.max(1);
        let mut wf = Vec::with_capacity(n * k);
        let mut bf = Vec::with_capacity(n);
        let mut colsum = Vec::with_capacity(n);
        for (j, row) in w.chunks(k).enumerate() {
            let mut b = bias.map_or(0.0, |b| f64::from(b[j]));
            let mut s = 0.0f64;
            for ((&wv, &g), &be) in row.iter().zip(gamma).zip(beta) {
                let scaled = (f64::from(wv) * f64::from(g)) as f32;
                wf.push(scaled);
                s += f64::from(scaled);
                b += f64::from(wv) * f64::from(be);
            }
            bf.push(b as f32);
            colsum.push(s as f32);
        }
        (wf, bf, colsum)
    }
}

impl OpInfo for Linear {
    fn name(&self) -> &'static str {
        "linear"
    }
    fn reads(&self) -> Vec<Need> {
        let mut v = vec![
            Need::Exactly(self.x, self.m * self.k),
            Need::Exactly(self.w, self.n * self.k),
        ];
        v.extend(self.bias.map(|b| Need::Exactly(b, self.n)));
        v.extend(self.residual.map(|r| Need::Exactly(r, self.m * self.n)));
        v.extend(self.norm.map(|r| Need::Exactly(r.colsum, self.n)));
        v
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.m * self.n)
    }
    fn flops(&self) -> u64 {
        // The standardisation: about 5 operations per input value.
        let norm = if self.norm.is_some() {
            5 * product(&[self.m, self.k])
        } else {
            0
        };
        2 * product(&[self.m, self.k, self.n]) + norm
    }
}
