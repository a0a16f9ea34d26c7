//! Every WGSL kernel and every fast CPU kernel against the reference
//! backend on seeded random data, at shapes that fit no tile (1, 7, 33,
//! 197, 393, 1568 tokens; widths 4..192). Tolerance: max |gpu - reference|
//! ≤ TOL · max(1, |reference|); `run_both` holds the fast CPU to it too.

mod common;

use std::sync::Arc;

use common::{assert_close, run_both};
use vitped::gpu::KernelFamily;
use vitped::graph::Graph;
use vitped::ops::{
    Activation, Add, AddPositions, Attention, Concat, CopyPart, FeatureTokens, LayerNorm, Linear,
    LstmRecurrent, MeanPool, PatchEmbed, Patchify, Unary, UnaryFn,
};
use vitped::rng::Rng;

const TOL: f32 = 1e-4;

fn data(rng: &mut Rng, n: usize) -> Vec<f32> {
    rng.vec_uniform(n, 1.0)
}

fn linear_case(m: usize, k: usize, n: usize, act: Activation, variant: KernelFamily) {
    let mut rng = Rng::new((m * 1000 + k * 10 + n) as u64);
    let mut g = Graph::default();
    let x = g.input("x", vec![m, k]);
    let w = g.constant("w", vec![n, k], Arc::new(rng.vec_uniform(n * k, 0.3)));
    let b = g.constant("b", vec![n], Arc::new(data(&mut rng, n)));
    let y = g.temp("y", vec![m, n]);
    g.push(Linear {
        x,
        w,
        bias: Some(b),
        y,
        m,
        k,
        n,
        act,
        residual: None,
        norm: None,
    })
    .unwrap();
    let (reference, gpu) = run_both(&g, &[data(&mut rng, m * k)], y, Some(variant));
    assert_close(
        &gpu,
        &reference,
        TOL,
        &format!("linear {m}x{k}->{n} {act:?} {variant:?}"),
    );
}

/// (m, k, n) with K a multiple of 4, from one row to a ViViT-sized layer.
const LINEAR_SHAPES: &[(usize, usize, usize)] = &[
    (1, 4, 1),
    (7, 36, 33),
    (33, 64, 197),
    (197, 192, 96),
    (393, 128, 64),
    (1568, 192, 768),
];

fn linear_variant_cases(variant: KernelFamily) {
    for &(m, k, n) in LINEAR_SHAPES {
        linear_case(m, k, n, Activation::None, variant);
    }
    linear_case(33, 96, 7, Activation::GeluErf, variant);
}

#[test]
fn linear_blocked_matches_cpu() {
    linear_variant_cases(KernelFamily::Blocked);
    linear_case(7, 64, 33, Activation::GeluTanh, KernelFamily::Blocked);
}

#[test]
fn linear_tiled_matches_cpu() {
    linear_variant_cases(KernelFamily::Tiled);
}

/// The 8-lane subgroup kernel (lavapipe's default): rows that fill no
/// workgroup of any of its three widths (128, 64 and 32 rows; 192 and 256
/// rows take the 64- and 128-row ones), columns that fill no 8-column one.
#[test]
fn linear_subgroup_matches_cpu() {
    linear_variant_cases(KernelFamily::Subgroup);
    linear_case(7, 64, 33, Activation::GeluTanh, KernelFamily::Subgroup);
    linear_case(129, 36, 9, Activation::GeluErf, KernelFamily::Subgroup);
    linear_case(192, 16, 17, Activation::None, KernelFamily::Subgroup);
    linear_case(256, 8, 15, Activation::GeluErf, KernelFamily::Subgroup);
}

#[test]
fn linear_odd_width_matches_cpu() {
    // K not a multiple of 4 takes the scalar kernel whatever the variant.
    for &(m, k, n) in &[(1, 1, 1), (7, 7, 5), (33, 33, 64), (197, 15, 4)] {
        linear_case(m, k, n, Activation::GeluErf, KernelFamily::Blocked);
    }
}

/// `y = act(x·wᵀ + b) + r` fused, on each kernel (K % 4 ≠ 0 takes the
/// scalar one), against the reference linear plus the sum done here.
#[test]
fn linear_with_a_residual_matches_the_reference_plus_the_sum() {
    for &(m, k, n, variant) in &[
        (1, 4, 1, KernelFamily::Blocked),
        (33, 64, 197, KernelFamily::Blocked),
        (7, 36, 33, KernelFamily::Tiled),
        (197, 192, 96, KernelFamily::Tiled),
        (33, 33, 7, KernelFamily::Blocked),
        (130, 68, 13, KernelFamily::Subgroup),
        (1, 4, 1, KernelFamily::Subgroup),
    ] {
        let mut rng = Rng::new((m * 7 + n) as u64);
        let wd = rng.vec_uniform(n * k, 0.3);
        let bd = data(&mut rng, n);
        let (xd, rd) = (data(&mut rng, m * k), data(&mut rng, m * n));
        let mut g = Graph::default();
        let x = g.input("x", vec![m, k]);
        let r = g.input("r", vec![m, n]);
        let w = g.constant("w", vec![n, k], Arc::new(wd.clone()));
        let b = g.constant("b", vec![n], Arc::new(bd.clone()));
        let y = g.temp("y", vec![m, n]);
        g.push(Linear {
            x,
            w,
            bias: Some(b),
            y,
            m,
            k,
            n,
            act: Activation::GeluErf,
            residual: Some(r),
            norm: None,
        })
        .unwrap();
        let mut want = vec![0.0; m * n];
        vitped::reference::linear::linear(
            &xd,
            &wd,
            Some(&bd),
            &mut want,
            k,
            n,
            Activation::GeluErf,
        );
        want.iter_mut().zip(&rd).for_each(|(a, b)| *a += b);
        let (reference, gpu) = run_both(&g, &[xd, rd], y, Some(variant));
        let what = format!("linear+residual {m}x{k}->{n} {variant:?}");
        assert_close(&reference, &want, TOL, &format!("reference {what}"));
        assert_close(&gpu, &want, TOL, &format!("gpu {what}"));
    }
}

/// A LayerNorm folded into the linear layer after it (`ops::RowNorm`)
/// against the CPU reference LayerNorm and linear layer apart: every kernel
/// family (blocked and subgroup fold it in one pass; tiled, and K not a
/// multiple of 4 anywhere, standardise into scratch first), rows and columns
/// that fill no tile, rows with a mean far from zero.
#[test]
fn linear_with_folded_layernorm_matches_layernorm_then_linear() {
    use vitped::ops::RowNorm;
    use vitped::reference::{layer_norm::layernorm, linear::linear};
    for &(m, k, n, offset) in &[
        (1, 4, 1, 0.0),
        (7, 36, 5, 0.0),
        (5, 18, 7, 0.0),
        (33, 64, 197, 0.0),
        (130, 64, 192, 50.0),
        (200, 128, 33, -20.0),
    ] {
        let mut rng = Rng::new((m * 7 + k) as u64);
        let x: Vec<f32> = (0..m * k).map(|_| rng.uniform(2.0) + offset).collect();
        let w = rng.vec_uniform(n * k, 0.3);
        let b = rng.vec_uniform(n, 0.3);
        let gamma: Vec<f32> = (0..k).map(|_| 1.0 + rng.uniform(0.5)).collect();
        let beta = rng.vec_uniform(k, 0.5);
        let eps = 1e-6;
        let mut h = vec![0.0; m * k];
        layernorm(&x, &gamma, &beta, &mut h, k, eps);
        let mut want = vec![0.0; m * n];
        linear(&h, &w, Some(&b), &mut want, k, n, Activation::GeluErf);

        let (wf, bf, colsum) = RowNorm::fold(&w, Some(&b), &gamma, &beta);
        let mut g = Graph::default();
        let xv = g.input("x", vec![m, k]);
        let wv = g.constant("w", vec![n, k], Arc::new(wf));
        let bv = g.constant("b", vec![n], Arc::new(bf));
        let cv = g.constant("colsum", vec![n], Arc::new(colsum));
        let y = g.temp("y", vec![m, n]);
        g.push(Linear {
            x: xv,
            w: wv,
            bias: Some(bv),
            y,
            m,
            k,
            n,
            act: Activation::GeluErf,
            residual: None,
            norm: Some(RowNorm { colsum: cv, eps }),
        })
        .unwrap();
        for variant in [
            KernelFamily::Blocked,
            KernelFamily::Subgroup,
            KernelFamily::Tiled,
        ] {
            let (reference, gpu) = run_both(&g, std::slice::from_ref(&x), y, Some(variant));
            let what = format!("folded norm {m}x{k}->{n} offset {offset} {variant:?}");
            assert_close(&reference, &want, TOL, &format!("reference {what}"));
            assert_close(&gpu, &want, TOL, &format!("gpu {what}"));
        }
    }
}

fn attention_case(
    groups: usize,
    tokens: usize,
    heads: usize,
    head_dim: usize,
    causal: bool,
    variant: KernelFamily,
) {
    let mut rng = Rng::new((tokens * 31 + heads) as u64);
    let d = heads * head_dim;
    let mut g = Graph::default();
    let qkv = g.input("qkv", vec![groups, tokens, 3 * d]);
    let y = g.temp("y", vec![groups, tokens, d]);
    g.push(Attention {
        qkv,
        y,
        groups,
        tokens,
        heads,
        head_dim,
        causal,
    })
    .unwrap();
    let input: Vec<f32> = (0..groups * tokens * 3 * d)
        .map(|_| rng.uniform(2.0))
        .collect();
    let (reference, gpu) = run_both(&g, &[input], y, Some(variant));
    assert_close(
        &gpu,
        &reference,
        TOL,
        &format!("attention g{groups} n{tokens} h{heads} dh{head_dim} causal={causal} {variant:?}"),
    );
}

/// Both kernel families: the blocked one runs the plain kernels, the
/// subgroup one (lavapipe's default) shares keys across the subgroup for
/// head widths 16, 32, 48 and 64, with token counts that fill no block of 8.
#[test]
fn attention_matches_cpu() {
    for variant in [KernelFamily::Blocked, KernelFamily::Subgroup] {
        attention_cases(variant);
    }
}

fn attention_cases(variant: KernelFamily) {
    for &(groups, tokens, heads, dh) in &[
        (1, 1, 1, 4),
        (2, 7, 2, 18),
        (3, 33, 4, 16),
        (1, 197, 3, 32),
        (2, 393, 4, 24),
        // The widths with kernels of their own (gpu/kernels/attention.rs).
        (2, 9, 2, 48),
        (1, 65, 1, 64),
        (3, 1, 2, 16),
        (2, 8, 1, 32),
    ] {
        attention_case(groups, tokens, heads, dh, false, variant);
        attention_case(groups, tokens, heads, dh, true, variant);
    }
    // Odd head widths and the largest the kernel takes.
    attention_case(2, 7, 1, 2, false, variant);
    attention_case(1, 33, 1, 128, true, variant);
}

#[test]
fn attention_long_sequence_matches_cpu() {
    // A 224×224×16 clip with 2×16×16 tubelets: 1568 tokens, d 192, 4 heads.
    for variant in [KernelFamily::Blocked, KernelFamily::Subgroup] {
        attention_case(1, 1568, 4, 48, false, variant);
    }
}

#[test]
fn layernorm_matches_cpu() {
    for &(rows, width) in &[
        (1, 4),
        (7, 36),
        (33, 64),
        (5, 1),
        (3, 33),
        (197, 96),
        (2, 197),
        (393, 128),
        (1568, 192),
    ] {
        let mut rng = Rng::new(rows as u64);
        let mut g = Graph::default();
        let x = g.input("x", vec![rows, width]);
        let gamma = g.constant("g", vec![width], Arc::new(data(&mut rng, width)));
        let beta = g.constant("b", vec![width], Arc::new(data(&mut rng, width)));
        let y = g.temp("y", vec![rows, width]);
        g.push(LayerNorm {
            x,
            gamma,
            beta,
            y,
            rows,
            width,
            eps: 1e-6,
        })
        .unwrap();
        let input: Vec<f32> = (0..rows * width)
            .map(|i| rng.uniform(3.0) + (i % 5) as f32)
            .collect();
        // Blocked runs the per-row kernel, Tiled the workgroup-per-row one.
        for variant in [KernelFamily::Blocked, KernelFamily::Tiled] {
            let (reference, gpu) = run_both(&g, std::slice::from_ref(&input), y, Some(variant));
            assert_close(
                &gpu,
                &reference,
                TOL,
                &format!("layernorm {rows}x{width} {variant:?}"),
            );
        }
    }
}

#[test]
fn elementwise_matches_cpu() {
    for &len in &[1, 7, 33, 197 * 64, 1568 * 192] {
        let mut rng = Rng::new(len as u64);
        let a: Vec<f32> = (0..len).map(|_| rng.uniform(8.0)).collect();
        let b: Vec<f32> = (0..len).map(|_| rng.uniform(8.0)).collect();
        for kind in 0..4 {
            let mut g = Graph::default();
            let x = g.input("a", vec![len]);
            let z = g.input("b", vec![len]);
            let y = g.temp("y", vec![len]);
            let f = [UnaryFn::GeluErf, UnaryFn::GeluTanh, UnaryFn::Sigmoid];
            match f.get(kind) {
                Some(&f) => g.push(Unary { x, y, len, f }),
                None => g.push(Add { a: x, b: z, y, len }),
            }
            .unwrap();
            let (reference, gpu) = run_both(&g, &[a.clone(), b.clone()], y, None);
            assert_close(
                &gpu,
                &reference,
                TOL,
                &format!("elementwise kind {kind} len {len}"),
            );
        }
    }
}

#[test]
fn positions_match_cpu() {
    for &(groups, tokens, width) in &[
        (1, 1, 4),
        (2, 7, 36),
        (3, 33, 64),
        (1, 197, 96),
        (2, 393, 128),
        (1, 1568, 192),
    ] {
        let mut rng = Rng::new(tokens as u64);
        for learned in [false, true] {
            let mut g = Graph::default();
            let x = g.input("x", vec![groups, tokens, width]);
            let table = learned.then(|| {
                g.constant(
                    "pe",
                    vec![tokens, width],
                    Arc::new(data(&mut rng, tokens * width)),
                )
            });
            let y = g.temp("y", vec![groups, tokens, width]);
            g.push(AddPositions {
                x,
                table,
                y,
                groups,
                tokens,
                width,
            })
            .unwrap();
            let (reference, gpu) =
                run_both(&g, &[data(&mut rng, groups * tokens * width)], y, None);
            // sin/cos of angles up to 1567 rad: f32 argument rounding alone is ~1e-4.
            let tol = if learned { TOL } else { 5e-4 };
            assert_close(
                &gpu,
                &reference,
                tol,
                &format!("positions {groups}x{tokens}x{width} learned={learned}"),
            );
        }
    }
}

/// Seeded data of a tubelet embedding: Conv3d weight `[d, 3, kt, kh, kw]`,
/// bias, clips, and the patch matrix's rows and columns.
struct TubeletCase {
    weight: Vec<f32>,
    bias: Vec<f32>,
    frames: Vec<f32>,
    rows: usize,
    cols: usize,
}

impl TubeletCase {
    fn new(batch: usize, dims: [usize; 3], tubelet: [usize; 3], d: usize, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let [t, h, w] = dims;
        let [kt, kh, kw] = tubelet;
        let cols = 3 * kt * kh * kw;
        let weight = rng.vec_uniform(d * cols, 0.2);
        let bias = data(&mut rng, d);
        let frames = (0..batch * t * h * w * 3).map(|_| rng.unit()).collect();
        let rows = batch * (t / kt) * (h / kh) * (w / kw);
        TubeletCase {
            weight,
            bias,
            frames,
            rows,
            cols,
        }
    }
}

#[test]
fn tubelet_embedding_matches_direct_convolution() {
    // patchify (GPU) + linear (GPU) against the CPU's direct Conv3d.
    for &(batch, dims, tubelet, d) in &[
        (1, [2, 4, 4], [1, 2, 2], 4),
        (2, [4, 12, 8], [2, 4, 4], 36),
        (1, [16, 32, 32], [2, 8, 8], 64),
        (1, [4, 48, 48], [2, 16, 16], 96),
    ] {
        let TubeletCase {
            weight,
            bias,
            frames,
            rows,
            cols,
        } = TubeletCase::new(batch, dims, tubelet, d, d as u64);
        let [t, h, w] = dims;
        let ntok = rows / batch;
        let mut g = Graph::default();
        let x = g.input("x", vec![batch, t, h, w, 3]);
        let cols_v = g.temp("cols", vec![batch * ntok, cols]);
        g.push(Patchify {
            x,
            y: cols_v,
            batch,
            frames: t,
            height: h,
            width: w,
            tubelet,
        })
        .unwrap();
        let wv = g.constant(
            "w",
            vec![d, cols],
            Arc::new(Patchify::pixel_order_weight(&weight, d, tubelet)),
        );
        let bv = g.constant("b", vec![d], Arc::new(bias.clone()));
        let y = g.temp("y", vec![batch * ntok, d]);
        g.push(Linear {
            x: cols_v,
            w: wv,
            bias: Some(bv),
            y,
            m: batch * ntok,
            k: cols,
            n: d,
            act: Activation::None,
            residual: None,
            norm: None,
        })
        .unwrap();
        let (reference, gpu) = run_both(&g, std::slice::from_ref(&frames), y, None);
        let direct = common::tubelet_conv(&frames, &weight, &bias, batch, dims, tubelet);
        assert_close(
            &reference,
            &direct,
            TOL,
            "reference patchify+linear vs direct conv",
        );
        assert_close(
            &gpu,
            &direct,
            TOL,
            &format!("gpu tubelet {dims:?} {tubelet:?} d{d}"),
        );
    }
}

/// The fused op against the same direct Conv3d, on both kernel families:
/// the subgroup one reads the tubelets in place (kw % 4 == 0), the blocked
/// one (and kw = 2 anywhere) patches into scratch and runs its linear
/// kernel; rows and widths that fill no tile.
#[test]
fn patch_embed_matches_direct_convolution() {
    for &(batch, dims, tubelet, d) in &[
        (1, [2, 4, 4], [1, 2, 2], 4),
        (2, [4, 12, 8], [2, 4, 4], 36),
        (3, [2, 16, 20], [2, 4, 4], 7),
        (1, [16, 32, 32], [2, 8, 8], 64),
        (2, [4, 48, 48], [2, 16, 16], 33),
    ] {
        let TubeletCase {
            weight,
            bias,
            frames,
            rows,
            cols,
        } = TubeletCase::new(batch, dims, tubelet, d, d as u64 + 7);
        let [t, h, w] = dims;
        let mut g = Graph::default();
        let x = g.input("x", vec![batch, t, h, w, 3]);
        let wv = g.constant(
            "w",
            vec![d, cols],
            Arc::new(Patchify::pixel_order_weight(&weight, d, tubelet)),
        );
        let bv = g.constant("b", vec![d], Arc::new(bias.clone()));
        let y = g.temp("y", vec![rows, d]);
        g.push(PatchEmbed {
            x,
            w: wv,
            bias: Some(bv),
            y,
            batch,
            frames: t,
            height: h,
            width: w,
            tubelet,
            d,
        })
        .unwrap();
        let direct = common::tubelet_conv(&frames, &weight, &bias, batch, dims, tubelet);
        for variant in [KernelFamily::Blocked, KernelFamily::Subgroup] {
            let (reference, gpu) = run_both(&g, std::slice::from_ref(&frames), y, Some(variant));
            let what = format!("patch embed {batch}x{dims:?} {tubelet:?} d{d} {variant:?}");
            assert_close(&reference, &direct, TOL, &format!("reference {what}"));
            assert_close(&gpu, &direct, TOL, &format!("gpu {what}"));
        }
    }
}

#[test]
fn feature_tokens_match_cpu() {
    for &(rows, features, width) in &[(1, 1, 4), (7, 5, 36), (15, 7, 64), (33 * 15, 11, 96)] {
        let mut rng = Rng::new(rows as u64);
        let mut g = Graph::default();
        let x = g.input("x", vec![rows, features]);
        let w = g.constant(
            "w",
            vec![features, width],
            Arc::new(data(&mut rng, features * width)),
        );
        let b = g.constant(
            "b",
            vec![features, width],
            Arc::new(data(&mut rng, features * width)),
        );
        let y = g.temp("y", vec![rows, features, width]);
        g.push(FeatureTokens {
            x,
            w,
            b,
            y,
            rows,
            features,
            width,
        })
        .unwrap();
        let (reference, gpu) = run_both(&g, &[data(&mut rng, rows * features)], y, None);
        assert_close(
            &gpu,
            &reference,
            TOL,
            &format!("feature tokens {rows}x{features}x{width}"),
        );
    }
}

#[test]
fn mean_pool_matches_cpu() {
    for &(groups, tokens, width) in &[
        (1, 1, 4),
        (7, 7, 36),
        (3, 33, 64),
        (2, 197, 96),
        (1, 1568, 192),
    ] {
        for skip_first in [false, true] {
            if skip_first && tokens == 1 {
                continue; // nothing left to average
            }
            let mut rng = Rng::new(tokens as u64);
            let mut g = Graph::default();
            let x = g.input("x", vec![groups, tokens, width]);
            let y = g.temp("y", vec![groups, width]);
            g.push(MeanPool {
                x,
                y,
                groups,
                tokens,
                width,
                skip_first,
            })
            .unwrap();
            let (reference, gpu) =
                run_both(&g, &[data(&mut rng, groups * tokens * width)], y, None);
            assert_close(
                &gpu,
                &reference,
                TOL,
                &format!("mean pool {groups}x{tokens}x{width}"),
            );
        }
    }
}

#[test]
fn concat_matches_cpu() {
    // Prepend a CLS (broadcast), then two token runs: [cls | a (7 tokens) | b (33 tokens)], width 36.
    let (groups, width) = (3, 36);
    let mut rng = Rng::new(9);
    let mut g = Graph::default();
    let a = g.input("a", vec![groups, 7, width]);
    let b = g.input("b", vec![groups, 33, width]);
    let cls = g.constant("cls", vec![width], Arc::new(data(&mut rng, width)));
    let out_width = 41 * width;
    let y = g.temp("y", vec![groups, 41, width]);
    g.push(Concat {
        parts: vec![
            CopyPart {
                src: cls,
                src_stride: 0,
                src_offset: 0,
                len: width,
                dst_offset: 0,
            },
            CopyPart {
                src: a,
                src_stride: 7 * width,
                src_offset: 0,
                len: 7 * width,
                dst_offset: width,
            },
            CopyPart {
                src: b,
                src_stride: 33 * width,
                src_offset: 0,
                len: 33 * width,
                dst_offset: 8 * width,
            },
        ],
        y,
        groups,
        out_width,
    })
    .unwrap();
    let av = data(&mut rng, groups * 7 * width);
    let bv = data(&mut rng, groups * 33 * width);
    let (reference, gpu) = run_both(&g, &[av.clone(), bv], y, None);
    assert_eq!(gpu, reference, "concat must copy exactly");
    assert_eq!(&reference[width..8 * width], &av[..7 * width]);
}

#[test]
fn lstm_matches_cpu() {
    for &(batch, steps, hidden) in &[(1, 1, 4), (3, 7, 33), (2, 33, 64), (7, 16, 128)] {
        let mut rng = Rng::new(hidden as u64);
        let mut g = Graph::default();
        let xproj = g.input("xproj", vec![batch, steps, 4 * hidden]);
        let w_hh = g.constant(
            "w_hh",
            vec![4 * hidden, hidden],
            Arc::new(rng.vec_uniform(4 * hidden * hidden, 0.3)),
        );
        let y = g.temp("y", vec![batch, hidden]);
        g.push(LstmRecurrent {
            xproj,
            w_hh,
            y,
            batch,
            steps,
            hidden,
        })
        .unwrap();
        let (reference, gpu) = run_both(&g, &[data(&mut rng, batch * steps * 4 * hidden)], y, None);
        assert_close(
            &gpu,
            &reference,
            TOL,
            &format!("lstm b{batch} t{steps} h{hidden}"),
        );
    }
}

#[test]
fn every_kernel_compiles_with_every_activation() {
    let ctx = common::gpu();
    let kernels = vitped::gpu::kernels::all_kernels();
    let mut names: Vec<&str> = kernels.iter().map(|k| k.name).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), kernels.len(), "kernel names must be unique");
    for k in kernels {
        let acts: &[Activation] = if k.activation && k.name.starts_with("linear") {
            &[Activation::None, Activation::GeluErf, Activation::GeluTanh]
        } else {
            &[Activation::None]
        };
        for &act in acts {
            let constants = vitped::gpu::kernels::activation_constants(act);
            ctx.pipelines
                .get(&ctx.device, k, constants)
                .unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn a_mis_sized_operand_is_refused_when_pushed() {
    let mut g = Graph::default();
    let x = g.input("x", vec![3, 4]);
    let w = g.constant("w", vec![5, 4], Arc::new(vec![0.0; 20]));
    let y = g.temp("y", vec![3, 6]);
    let e = g
        .push(Linear {
            x,
            w,
            bias: None,
            y,
            m: 3,
            k: 4,
            n: 5,
            act: Activation::None,
            residual: None,
            norm: None,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("`y` [3, 6] (18 elements) but needs 15"), "{e}");
}

/// A conv2d graph over `[batch, h, w, cin]` with seeded weights; (graph, x, y).
#[allow(clippy::too_many_arguments)]
fn conv_graph(
    batch: usize,
    h: usize,
    w: usize,
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    pad: [usize; 4],
    groups: usize,
    act: vitped::ops::ConvActivation,
) -> (Graph, Vec<f32>, usize) {
    let mut rng = Rng::new((h * 100 + cin * 10 + cout + k) as u64);
    let op0 = vitped::ops::Conv2d {
        x: 0,
        w: 0,
        bias: None,
        y: 0,
        batch,
        height: h,
        width: w,
        cin,
        cout,
        kernel: [k, k],
        stride: [stride, stride],
        pad,
        groups,
        act,
    };
    let [oh, ow] = op0.out_size();
    let mut g = Graph::default();
    let x = g.input("x", vec![batch, h, w, cin]);
    let wv = g.constant(
        "w",
        vec![cout, k, k, cin / groups],
        Arc::new(rng.vec_uniform(cout * k * k * cin / groups, 0.5)),
    );
    let bv = g.constant("b", vec![cout], Arc::new(data(&mut rng, cout)));
    let y = g.temp("y", vec![batch, oh, ow, cout]);
    g.push(vitped::ops::Conv2d {
        x,
        w: wv,
        bias: Some(bv),
        y,
        ..op0
    })
    .unwrap();
    // Large enough inputs that ReLU6's upper clamp is reached.
    let gain = if act == vitped::ops::ConvActivation::Relu6 {
        20.0
    } else {
        1.0
    };
    let x_data = data(&mut rng, batch * h * w * cin)
        .iter()
        .map(|v| v * gain)
        .collect();
    (g, x_data, y)
}

/// Conv2d on the GPU against the CPU reference: kernel 1 and 3, stride 1 and
/// 2, symmetric and TF-"SAME"-style uneven padding, groups (depthwise
/// included), every fused activation, at sizes that fit no workgroup.
#[test]
fn conv2d_matches_cpu() {
    use vitped::ops::ConvActivation as A;
    for &(b, h, w, cin, cout, k, s, pad, groups, act) in &[
        (1, 7, 5, 3, 4, 3, 1, [1, 1, 1, 1], 1, A::None),
        (2, 9, 9, 8, 8, 3, 2, [1, 1, 1, 1], 8, A::LeakyRelu(0.1)),
        (1, 13, 11, 6, 10, 1, 1, [0, 0, 0, 0], 2, A::Relu),
        (1, 16, 16, 5, 7, 3, 2, [0, 0, 1, 1], 1, A::Silu),
        (3, 1, 1, 4, 33, 1, 1, [0, 0, 0, 0], 1, A::None),
        (1, 33, 20, 16, 16, 3, 1, [1, 1, 1, 1], 16, A::LeakyRelu(0.2)),
        // cin a multiple of 4, one group: the blocked (implicit GEMM) kernel,
        // with pixels and channels that fill no 4×4 block.
        (2, 13, 11, 8, 7, 3, 2, [1, 0, 1, 1], 1, A::LeakyRelu(0.1)),
        (1, 33, 19, 12, 33, 3, 1, [1, 1, 1, 1], 1, A::Silu),
        (1, 7, 7, 4, 5, 1, 1, [0, 0, 0, 0], 1, A::Relu),
        (1, 1, 1, 4, 1, 3, 1, [1, 1, 1, 1], 1, A::None),
        // MoveNet's: depthwise 3×3 stride 2 with SAME padding, and a blocked 1×1, ReLU6.
        (1, 19, 17, 6, 6, 3, 2, [0, 0, 1, 1], 6, A::Relu6),
        (2, 11, 9, 8, 12, 1, 1, [0, 0, 0, 0], 1, A::Relu6),
        // 1×1 to one and to three channels (MoveNet's centre head): dot
        // products on the CPU, and enough pixels to run in parallel there.
        (1, 33, 41, 96, 1, 1, 1, [0, 0, 0, 0], 1, A::None),
        (2, 9, 7, 24, 3, 1, 1, [0, 0, 0, 0], 1, A::Relu6),
    ] {
        let (g, x, y) = conv_graph(b, h, w, cin, cout, k, s, pad, groups, act);
        let (reference, gpu) = run_both(&g, &[x], y, None);
        assert_close(
            &gpu,
            &reference,
            TOL,
            &format!("conv2d {h}x{w}x{cin}->{cout} k{k} s{s} {pad:?} g{groups} {act:?}"),
        );
    }
}

#[test]
fn conv2d_refuses_bad_geometry_by_name() {
    use vitped::ops::ConvActivation as A;
    let push = |cin, cout, k, s, pad, groups| {
        let mut g = Graph::default();
        let x = g.input("x", vec![1, 4, 4, cin]);
        let w = g.temp("w", vec![1]);
        let y = g.temp("y", vec![1]);
        g.push(vitped::ops::Conv2d {
            x,
            w,
            bias: None,
            y,
            batch: 1,
            height: 4,
            width: 4,
            cin,
            cout,
            kernel: [k, k],
            stride: [s, s],
            pad,
            groups,
            act: A::None,
        })
        .unwrap_err()
        .to_string()
    };
    assert!(push(6, 4, 3, 1, [0; 4], 4).contains("groups 4 must divide"));
    assert!(push(4, 4, 3, 0, [0; 4], 1).contains("stride"));
    assert!(push(4, 4, 3, 1, [3, 0, 0, 0], 1).contains("padding"));
    assert!(push(4, 4, 5, 1, [0; 4], 1).contains("smaller than the kernel"));
}

/// Max-pooling and both resizes on the GPU against the CPU reference, at
/// sizes that fit no workgroup (down- and up-sampling, odd factors).
#[test]
fn pool_and_resize_match_cpu() {
    use vitped::ops::{MaxPool2d, Resize2d, ResizeMode};
    let mut rng = Rng::new(77);
    for &(b, h, w, c, k, s, pad) in &[
        (1, 7, 5, 3, 3, 2, [1, 1, 1, 1]),
        (2, 16, 16, 8, 2, 2, [0, 0, 0, 0]),
        (1, 13, 9, 5, 3, 1, [1, 1, 1, 1]),
    ] {
        let op0 = MaxPool2d {
            x: 0,
            y: 0,
            batch: b,
            height: h,
            width: w,
            channels: c,
            kernel: [k, k],
            stride: [s, s],
            pad,
        };
        let [oh, ow] = op0.out_size();
        let mut g = Graph::default();
        let x = g.input("x", vec![b, h, w, c]);
        let y = g.temp("y", vec![b, oh, ow, c]);
        g.push(MaxPool2d { x, y, ..op0 }).unwrap();
        let (reference, gpu) = run_both(&g, &[data(&mut rng, b * h * w * c)], y, None);
        assert_eq!(gpu, reference, "max_pool2d {h}x{w}x{c} k{k} s{s}");
    }
    for &(b, h, w, c, out) in &[
        (1, 7, 5, 3, [13, 10]),
        (2, 13, 13, 4, [26, 26]),
        (1, 26, 20, 2, [13, 7]),
        (1, 1, 1, 3, [4, 2]),
    ] {
        for mode in [ResizeMode::Nearest, ResizeMode::Bilinear] {
            let mut g = Graph::default();
            let x = g.input("x", vec![b, h, w, c]);
            let y = g.temp("y", vec![b, out[0], out[1], c]);
            g.push(Resize2d {
                x,
                y,
                batch: b,
                height: h,
                width: w,
                channels: c,
                out,
                mode,
            })
            .unwrap();
            let (reference, gpu) = run_both(&g, &[data(&mut rng, b * h * w * c)], y, None);
            assert_close(
                &gpu,
                &reference,
                1e-6,
                &format!("resize {h}x{w} -> {out:?} {mode:?}"),
            );
        }
    }
}

#[test]
fn softmax_matches_cpu() {
    let mut rng = Rng::new(8);
    for &(rows, width) in &[(1, 1), (7, 8), (33, 17), (197, 8)] {
        let mut g = Graph::default();
        let x = g.input("x", vec![rows, width]);
        let y = g.temp("y", vec![rows, width]);
        g.push(vitped::ops::Softmax { x, y, rows, width }).unwrap();
        let input: Vec<f32> = data(&mut rng, rows * width)
            .iter()
            .map(|v| 10.0 * v)
            .collect();
        let (reference, gpu) = run_both(&g, &[input], y, None);
        assert_close(&gpu, &reference, TOL, &format!("softmax {rows}x{width}"));
        for row in reference.chunks(width) {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }
}

/// The fused encoder block on the GPU against its CPU twin, at token counts,
/// widths and head counts that fit no 64-lane workgroup evenly, causal and
/// not, both GELUs, with and without fc2's activation.
#[test]
fn encoder_block_matches_cpu() {
    use vitped::ops::{Activation as A, EncoderBlock};
    for &(groups, tokens, d, heads, mlp, causal, act, act2) in &[
        (2, 1, 4, 1, 8, false, A::GeluErf, A::None),
        (3, 7, 12, 3, 20, true, A::GeluTanh, A::GeluTanh),
        (1, 33, 16, 2, 16, false, A::GeluErf, A::None),
        (5, 15, 32, 2, 64, true, A::GeluErf, A::GeluErf),
    ] {
        assert!(EncoderBlock::fits(tokens, d, heads, mlp));
        let mut rng = Rng::new((tokens * 31 + d) as u64);
        let mut g = Graph::default();
        let x = g.input("x", vec![groups, tokens, d]);
        let n = EncoderBlock::params_len(d, mlp);
        let params = g.constant("p", vec![n], Arc::new(rng.vec_uniform(n, 0.4)));
        let y = g.temp("y", vec![groups, tokens, d]);
        g.push(EncoderBlock {
            x,
            params,
            y,
            groups,
            tokens,
            d,
            heads,
            mlp_dim: mlp,
            causal,
            eps: 1e-5,
            act,
            act2,
        })
        .unwrap();
        let input = rng.vec_uniform(groups * tokens * d, 1.0);
        let (reference, gpu) = run_both(&g, &[input], y, None);
        assert_close(
            &gpu,
            &reference,
            TOL,
            &format!("encoder_block g{groups} t{tokens} d{d} h{heads} m{mlp} causal {causal}"),
        );
    }
}

/// A CPU plan keeps a weight it reads packed only as its panels: the
/// graph's copy of it is not held twice, and the run still equals the
/// reference's.
#[test]
fn a_cpu_plan_holds_a_packed_weight_once() {
    let (m, k, n) = (5, 24, 40);
    let mut rng = Rng::new(7);
    let mut g = Graph::default();
    let x = g.input("x", vec![m, k]);
    let w_data = Arc::new(rng.vec_uniform(n * k, 0.3));
    let w = g.constant("w", vec![n, k], w_data.clone());
    let y = g.temp("y", vec![m, n]);
    g.push(Linear {
        x,
        w,
        bias: None,
        y,
        m,
        k,
        n,
        act: Activation::None,
        residual: None,
        norm: None,
    })
    .unwrap();
    let xs = data(&mut rng, m * k);
    let mut cpu = vitped::runtime::backend::Backend::cpu()
        .plan(&g, &[y])
        .unwrap();
    let mut reference = vitped::runtime::backend::Backend::reference()
        .plan(&g, &[y])
        .unwrap();
    drop(g);
    // The test's own and the reference plan's: the CPU plan holds panels.
    assert_eq!(Arc::strong_count(&w_data), 2);
    cpu.run_with(&[(x, &xs)]).unwrap();
    reference.run_with(&[(x, &xs)]).unwrap();
    assert_close(
        cpu.read(y).unwrap(),
        reference.read(y).unwrap(),
        TOL,
        "packed linear",
    );
}
