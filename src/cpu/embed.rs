//! Token embeddings: positions, tubelets, FT-Transformer feature tokens.

/// Sinusoidal PE: `PE[p, 2i] = sin(p / 10000^(2i/d))`, `PE[p, 2i+1] = cos(..)`.
/// Computed in f32 the way the WGSL kernel computes it.
pub fn sinusoidal(p: usize, c: usize, width: usize) -> f32 {
    let i2 = (c - c % 2) as f32;
    let angle = p as f32 * (-(i2 / width as f32) * 10000f32.ln()).exp();
    if c.is_multiple_of(2) {
        angle.sin()
    } else {
        angle.cos()
    }
}

/// `y[g, p, c] = x[g, p, c] + PE[p, c]` (table `[tokens, width]`, or sinusoidal).
pub fn add_positions(x: &[f32], table: Option<&[f32]>, y: &mut [f32], tokens: usize, width: usize) {
    for (idx, (o, &v)) in y.iter_mut().zip(x).enumerate() {
        let p = (idx / width) % tokens;
        let c = idx % width;
        let pe = match table {
            Some(t) => t[p * width + c],
            None => sinusoidal(p, c, width),
        };
        *o = v + pe;
    }
}

/// im2col for tubelets: `x [B, T, H, W, 3]` → `y [B, nt·nh·nw, 3·kt·kh·kw]`,
/// token order t', h', w' (t' slowest), column order c, a, b, e (Conv3d weights).
pub fn patchify(x: &[f32], y: &mut [f32], batch: usize, dims: [usize; 3], tubelet: [usize; 3]) {
    let [t, h, w] = dims;
    let [kt, kh, kw] = tubelet;
    let (nt, nh, nw) = (t / kt, h / kh, w / kw);
    let cols = 3 * kt * kh * kw;
    let mut r = 0;
    for b in 0..batch {
        for tp in 0..nt {
            for hp in 0..nh {
                for wp in 0..nw {
                    let row = &mut y[r * cols..(r + 1) * cols];
                    let mut col = 0;
                    for c in 0..3 {
                        for a in 0..kt {
                            for bb in 0..kh {
                                for e in 0..kw {
                                    let (ft, fh, fw) = (tp * kt + a, hp * kh + bb, wp * kw + e);
                                    row[col] = x[(((b * t + ft) * h + fh) * w + fw) * 3 + c];
                                    col += 1;
                                }
                            }
                        }
                    }
                    r += 1;
                }
            }
        }
    }
}

/// The tubelet embedding written as the spec writes it, a 3-D convolution with
/// kernel = stride: the reference that `patchify` + linear is checked against.
/// `weight [d, 3, kt, kh, kw]`, `bias [d]`, output `[B, nt·nh·nw, d]`.
pub fn tubelet_conv(
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    batch: usize,
    dims: [usize; 3],
    tubelet: [usize; 3],
) -> Vec<f32> {
    let [t, h, w] = dims;
    let [kt, kh, kw] = tubelet;
    let d = bias.len();
    let (nt, nh, nw) = (t / kt, h / kh, w / kw);
    let mut y = Vec::with_capacity(batch * nt * nh * nw * d);
    for b in 0..batch {
        for tp in 0..nt {
            for hp in 0..nh {
                for wp in 0..nw {
                    #[allow(clippy::needless_range_loop)]
                    for o in 0..d {
                        let mut s = bias[o];
                        for c in 0..3 {
                            for a in 0..kt {
                                for bb in 0..kh {
                                    for e in 0..kw {
                                        let xi = (((b * t + tp * kt + a) * h + hp * kh + bb) * w
                                            + wp * kw
                                            + e)
                                            * 3
                                            + c;
                                        let wi = (((o * 3 + c) * kt + a) * kh + bb) * kw + e;
                                        s += x[xi] * weight[wi];
                                    }
                                }
                            }
                        }
                        y.push(s);
                    }
                }
            }
        }
    }
    y
}

/// `y[r, f, :] = x[r, f] · w[f, :] + b[f, :]`.
pub fn feature_tokens(
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    features: usize,
    width: usize,
) {
    for (i, &v) in x.iter().enumerate() {
        let f = i % features;
        let out = &mut y[i * width..(i + 1) * width];
        for c in 0..width {
            out[c] = v * w[f * width + c] + b[f * width + c];
        }
    }
}
