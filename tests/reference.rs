//! The reference backend's kernels against cases computed by hand (values from
//! the formulas, evaluated in f64 with Python's math module).

mod common;

use vitped::ops::{PatchEmbed, Patchify};
use vitped::reference::{add_positions, attention, layer_norm, patchify, unary};

fn close(got: f32, want: f64, what: &str) {
    assert!(
        (got as f64 - want).abs() <= 2e-6 * want.abs().max(1.0),
        "{what}: got {got}, want {want}"
    );
}

#[test]
fn attention_two_tokens_one_head() {
    // token 0: q = k = [1, 0], v = [1, 2]; token 1: q = k = [0, 1], v = [3, 4].
    let qkv = [1.0, 0.0, 1.0, 0.0, 1.0, 2.0, 0.0, 1.0, 0.0, 1.0, 3.0, 4.0];
    let mut y = [0.0f32; 4];
    attention::attention(&qkv, &mut y, 2, 1, 2, false);
    // softmax([1/√2, 0]) = [0.66976, 0.33024]
    let p = 0.669_761_549_326_656_9;
    close(y[0], p + (1.0 - p) * 3.0, "token 0 channel 0");
    close(y[1], 2.0 * p + (1.0 - p) * 4.0, "token 0 channel 1");
    close(y[2], (1.0 - p) + p * 3.0, "token 1 channel 0");
    close(y[3], 2.0 * (1.0 - p) + p * 4.0, "token 1 channel 1");
    // Causal: token 0 sees only itself.
    attention::attention(&qkv, &mut y, 2, 1, 2, true);
    close(y[0], 1.0, "causal token 0");
    close(y[1], 2.0, "causal token 0");
    close(y[2], (1.0 - p) + p * 3.0, "causal token 1");
}

#[test]
fn layernorm_of_a_known_vector() {
    // mean 2.5, biased variance 1.25.
    let mut y = [0.0f32; 4];
    layer_norm::layernorm(
        &[1.0, 2.0, 3.0, 4.0],
        &[1.0, 1.0, 2.0, 1.0],
        &[0.0, 0.0, 0.0, 1.0],
        &mut y,
        4,
        0.0,
    );
    let s = 1.25f64.sqrt();
    close(y[0], -1.5 / s, "x0");
    close(y[1], -0.5 / s, "x1");
    close(y[2], 2.0 * 0.5 / s, "x2 (gamma 2)");
    close(y[3], 1.5 / s + 1.0, "x3 (beta 1)");
}

#[test]
fn gelu_at_known_points() {
    // PyTorch: F.gelu(x) and F.gelu(x, approximate="tanh").
    for (x, erf, tanh) in [
        (0.0, 0.0, 0.0),
        (1.0, 0.841_344_746_068_542_9, 0.841_191_990_607_477_4),
        (-1.0, -0.158_655_253_931_457_05, -0.158_808_009_392_522_56),
        (2.0, 1.954_499_736_103_642, 1.954_597_694_087_775),
        (-3.0, -0.004_049_694_095_729_3, -0.003_637_392_031_786_26),
    ] {
        close(
            vitped::reference::unary::gelu_erf(x as f32),
            erf,
            &format!("gelu erf({x})"),
        );
        close(unary::gelu_tanh(x as f32), tanh, &format!("gelu tanh({x})"));
    }
    close(unary::sigmoid(0.0), 0.5, "sigmoid(0)");
    close(unary::sigmoid(2.0), 0.880_797_077_977_882_3, "sigmoid(2)");
}

#[test]
fn tubelet_1x2x2_on_a_known_image() {
    // One frame 2×2, pixel (h, w) channel c = (h·2 + w)·3 + c + 1, i.e. 1..12.
    let x: Vec<f32> = (1..=12).map(|v| v as f32).collect();
    // Output 0 sums the red channel; output 1 takes every channel of pixel (1, 0).
    let mut w = vec![0.0f32; 2 * 3 * 2 * 2];
    for b in 0..2 {
        for e in 0..2 {
            w[b * 2 + e] = 1.0; // [0, c=0, 0, b, e]
        }
    }
    for c in 0..3 {
        w[12 + c * 4 + 2] = 1.0; // [1, c, 0, b=1, e=0]
    }
    let y = common::tubelet_conv(&x, &w, &[0.5, 0.0], 1, [1, 2, 2], [1, 2, 2]);
    close(y[0], 1.0 + 4.0 + 7.0 + 10.0 + 0.5, "red sum + bias");
    close(y[1], 7.0 + 8.0 + 9.0, "pixel (1, 0)");
    // The im2col path lays the tubelet's pixels out in memory order, and the
    // weight's columns follow them: output 0 reads every red value.
    let mut cols = vec![0.0; 12];
    patchify::patchify(&x, &mut cols, 1, [1, 2, 2], [1, 2, 2]);
    assert_eq!(cols, x);
    let wp = Patchify::pixel_order_weight(&w, 2, [1, 2, 2]);
    assert_eq!(
        wp[..12],
        [1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    );
    assert_eq!(
        wp[12..],
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    );
}

/// Two clips, two tubelet frames, tubelets 2×2×2 of a 4×4 frame: the rows
/// come out t', h', w' (t' slowest), each the tubelet's pixels in memory order.
#[test]
fn patchify_rows_in_pixel_order() {
    let (b, t, h, w) = (2, 4, 4, 4);
    let x: Vec<f32> = (0..b * t * h * w * 3).map(|v| v as f32).collect();
    let mut y = vec![0.0; x.len()];
    patchify::patchify(&x, &mut y, b, [t, h, w], [2, 2, 2]);
    let at = |b: usize, f: usize, r: usize, c: usize, ch: usize| {
        x[(((b * t + f) * h + r) * w + c) * 3 + ch]
    };
    let mut want = Vec::new();
    for clip in 0..b {
        for tp in 0..2 {
            for hp in 0..2 {
                for wp in 0..2 {
                    for a in 0..2 {
                        for bb in 0..2 {
                            for e in 0..2 {
                                for ch in 0..3 {
                                    want.push(at(clip, 2 * tp + a, 2 * hp + bb, 2 * wp + e, ch));
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    assert_eq!(y, want);
}

/// The CPU's patch embeddings (indirect and slab by slab) against patchify
/// and the reference linear layer: several clips and tubelet frames, a
/// width that fills no block.
#[test]
fn patch_embed_fast_path_matches_reference() {
    use vitped::cpu::patch_embed::patch_embed;
    use vitped::reference::patch_embed::patch_embed as patch_embed_reference;
    let mut rng = vitped::rng::Rng::new(5);
    for &(batch, dims, tubelet, d) in &[
        (1, [2, 4, 4], [1, 2, 2], 3),
        (3, [4, 12, 8], [2, 4, 4], 37),
        (2, [16, 32, 32], [2, 16, 16], 64),
        // More weight panels than the indirect GEMM takes: the slab path.
        (1, [2, 32, 48], [2, 16, 16], 150),
    ] {
        let op = PatchEmbed {
            x: 0,
            w: 1,
            bias: Some(2),
            y: 3,
            batch,
            frames: dims[0],
            height: dims[1],
            width: dims[2],
            tubelet,
            d,
        };
        let x = rng.vec_uniform(batch * dims.iter().product::<usize>() * 3, 1.0);
        let w = rng.vec_uniform(d * op.cols(), 0.2);
        let bias = rng.vec_uniform(d, 0.2);
        let mut want = vec![0.0; op.rows() * d];
        let mut got = vec![0.0; op.rows() * d];
        patch_embed_reference(&op, &x, &w, Some(&bias), &mut want);
        let packed = packings(&w, d, op.cols());
        for wf in weight_forms(&w, &packed) {
            got.fill(f32::NAN);
            patch_embed(&op, &x, wf, Some(&bias), &mut got);
            for (i, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-4,
                    "{dims:?} {tubelet:?} d{d} {wf:?}: [{i}] {a} vs {b}"
                );
            }
        }
    }
}

#[test]
fn lstm_steps() {
    // hidden 1, input 1, x = 1 at both steps, w_ih = 0.5, bias 0.
    let w_ih = [0.5f32; 4];
    let bias = [0.0f32; 4];
    // One step, w_hh irrelevant: every gate sees 0.5.
    let h1 = common::lstm(&[1.0], &w_ih, &[0.25; 4], &bias, 1, 1, 1);
    close(h1[0], 0.174_269_718_656_105_08, "h after one step");
    // Two steps with w_hh = 0.25: gates see 0.5 + 0.25·h1; f·c carries the cell.
    let h2 = common::lstm(&[1.0, 1.0], &w_ih, &[0.25; 4], &bias, 1, 2, 1);
    close(h2[0], 0.290_145_633_819_165_2, "h after two steps");
}

#[test]
fn sinusoidal_positions_at_known_points() {
    // width 4: PE[p, 0] = sin(p), PE[p, 1] = cos(p), PE[p, 2] = sin(p/100), PE[p, 3] = cos(p/100).
    close(vitped::ops::sinusoidal(0, 0, 4), 0.0, "PE[0,0]");
    close(vitped::ops::sinusoidal(0, 1, 4), 1.0, "PE[0,1]");
    close(vitped::ops::sinusoidal(1, 0, 4), 1f64.sin(), "PE[1,0]");
    close(vitped::ops::sinusoidal(1, 1, 4), 1f64.cos(), "PE[1,1]");
    close(vitped::ops::sinusoidal(1, 2, 4), 0.01f64.sin(), "PE[1,2]");
    close(vitped::ops::sinusoidal(5, 3, 4), 0.05f64.cos(), "PE[5,3]");
    close(vitped::ops::sinusoidal(15, 2, 4), 0.15f64.sin(), "PE[15,2]");
}

#[test]
fn linear_by_hand() {
    // x = [1, 2], w = [[1, 0], [2, 3], [-1, 1]], bias = [0.5, 0, 1].
    let mut y = [0.0f32; 3];
    vitped::reference::linear::linear(
        &[1.0, 2.0],
        &[1.0, 0.0, 2.0, 3.0, -1.0, 1.0],
        Some(&[0.5, 0.0, 1.0]),
        &mut y,
        2,
        3,
        vitped::ops::Activation::None,
    );
    assert_eq!(y, [1.5, 8.0, 2.0]);
}

/// Weight `[n, k]` packed for every micro-kernel this CPU runs
/// (`cpu::gemm`), to run each fast path on its rows and on each packing.
fn packings(w: &[f32], n: usize, k: usize) -> Vec<(vitped::cpu::gemm::Isa, Vec<f32>)> {
    let pack = |i: vitped::cpu::gemm::Isa| (i, vitped::cpu::gemm::pack(w, n, k, i.tile().1));
    isas().into_iter().map(pack).collect()
}

/// Every micro-kernel instruction set this CPU runs, the one it picks among them.
fn isas() -> Vec<vitped::cpu::gemm::Isa> {
    use vitped::cpu::gemm::Isa;
    let isas = Isa::ALL;
    assert!(isas.contains(&Isa::detect()));
    isas.into_iter().filter(|i| i.available()).collect()
}

/// The rows of `w`, then each of its `packings`.
fn weight_forms<'a>(
    w: &'a [f32],
    packed: &'a [(vitped::cpu::gemm::Isa, Vec<f32>)],
) -> Vec<vitped::cpu::linear::Weight<'a>> {
    use vitped::cpu::linear::Weight;
    let panels = packed.iter().map(|(i, p)| Weight::Panels(*i, p));
    std::iter::once(Weight::Rows(w)).chain(panels).collect()
}

#[test]
fn the_gemm_linear_matches_the_reference_at_odd_shapes() {
    use vitped::ops::Activation;
    let mut rng = vitped::rng::Rng::new(11);
    for &(m, k, n) in &[
        (1, 1, 1),
        (7, 5, 3),
        (33, 36, 7),
        (197, 192, 96),
        (1, 768, 33),
        (393, 128, 64),
    ] {
        for act in [Activation::None, Activation::GeluErf, Activation::GeluTanh] {
            let x = rng.vec_uniform(m * k, 1.0);
            let w = rng.vec_uniform(n * k, 0.3);
            let b = rng.vec_uniform(n, 1.0);
            let (mut want, mut got) = (vec![0.0; m * n], vec![0.0; m * n]);
            vitped::reference::linear::linear(&x, &w, Some(&b), &mut want, k, n, act);
            vitped::cpu::linear::linear_gemm(&x, &w, Some(&b), &mut got, m, k, n, act);
            let e = common::max_rel_err(&got, &want);
            assert!(e <= 1e-5, "{m}x{k}->{n} {act:?}: {e:e}");
            let packed = packings(&w, n, k);
            for wf in weight_forms(&w, &packed) {
                for parallel in [false, true] {
                    got.fill(f32::NAN);
                    let b = Some(&b[..]);
                    vitped::cpu::linear::linear_gemm_on(
                        &x, wf, b, &mut got, m, k, n, act, parallel,
                    );
                    let e = common::max_rel_err(&got, &want);
                    assert!(e <= 1e-5, "{m}x{k}->{n} {act:?} {wf:?}: {e:e}");
                }
            }
        }
    }
}

#[test]
fn the_fused_layer_norm_and_residual_match_the_unfused_ops() {
    use vitped::cpu::linear::{linear_gemm_around, Around};
    use vitped::ops::Activation;
    use vitped::reference::linear::linear;
    let mut rng = vitped::rng::Rng::new(13);
    for &(m, k, n) in &[(1, 4, 3), (50, 36, 17), (197, 192, 96), (61, 300, 33)] {
        let x = rng.vec_uniform(m * k, 3.0);
        let w = rng.vec_uniform(n * k, 0.3);
        let b = rng.vec_uniform(n, 1.0);
        let r = rng.vec_uniform(m * n, 1.0);
        let eps = 1e-5;
        let mut standard = vec![0.0; m * k];
        vitped::cpu::layer_norm::standardise(&x, &mut standard, k, eps);
        let mut want = vec![0.0; m * n];
        linear(
            &standard,
            &w,
            Some(&b),
            &mut want,
            k,
            n,
            Activation::GeluErf,
        );
        want.iter_mut().zip(&r).for_each(|(y, r)| *y += r);
        let around = Around {
            standardise: Some(eps),
            residual: Some(&r),
        };
        let packed = packings(&w, n, k);
        for wf in weight_forms(&w, &packed) {
            for parallel in [false, true] {
                let mut got = vec![f32::NAN; m * n];
                let act = Activation::GeluErf;
                let (b, shape) = (Some(&b[..]), [m, k, n]);
                linear_gemm_around(&x, wf, b, &mut got, shape, act, parallel, around);
                let e = common::max_rel_err(&got, &want);
                assert!(e <= 1e-5, "{m}x{k}->{n} {wf:?} parallel={parallel}: {e:e}");
            }
        }
    }
}

#[test]
fn the_gemm_attention_matches_the_reference_at_odd_shapes() {
    let mut rng = vitped::rng::Rng::new(5);
    for &(groups, tokens, heads, dh) in &[
        (1, 1, 1, 4),
        (2, 7, 2, 18),
        (3, 33, 4, 16),
        (1, 197, 3, 32),
        (2, 65, 1, 7),
        (1, 100, 2, 40),
        // More keys than one pass of the micro-kernels takes (256): O is
        // summed in y over several passes; 4 blocks of queries and a part.
        (1, 300, 2, 24),
    ] {
        for causal in [false, true] {
            let d = heads * dh;
            let qkv = rng.vec_uniform(groups * tokens * 3 * d, 2.0);
            let (mut want, mut got) = (
                vec![0.0; groups * tokens * d],
                vec![0.0; groups * tokens * d],
            );
            attention::attention(&qkv, &mut want, tokens, heads, dh, causal);
            vitped::cpu::attention::attention_gemm(
                &qkv, &mut got, groups, tokens, heads, dh, causal,
            );
            let e = common::max_rel_err(&got, &want);
            assert!(
                e <= 1e-5,
                "g{groups} n{tokens} h{heads} dh{dh} causal={causal}: {e:e}"
            );
            for isa in isas() {
                got.fill(f32::NAN);
                let shape = [groups, tokens, heads, dh];
                vitped::cpu::attention::attention_on([isa; 2], &qkv, &mut got, shape, causal);
                let e = common::max_rel_err(&got, &want);
                assert!(
                    e <= 1e-5,
                    "{isa:?} g{groups} n{tokens} h{heads} dh{dh} causal={causal}: {e:e}"
                );
            }
        }
    }
}

#[test]
fn the_fast_unary_ops_and_softmax_match_their_references() {
    use vitped::cpu::softmax::{softmax_reference, softmax_rows};
    use vitped::ops::UnaryFn;
    let mut rng = vitped::rng::Rng::new(21);
    // Up to ±100: the sigmoid's saturation and exp_fast's clamp on both sides.
    let x = rng.vec_uniform(4099, 100.0);
    for (f, fast) in [
        (
            UnaryFn::Sigmoid,
            vitped::cpu::unary::unary_fast as fn(UnaryFn, &[f32], &mut [f32]),
        ),
        (UnaryFn::Sigmoid, vitped::cpu::unary::unary_wide),
        (UnaryFn::GeluErf, vitped::cpu::unary::unary_fast),
        (UnaryFn::GeluTanh, vitped::cpu::unary::unary_fast),
    ] {
        let (mut want, mut got) = (vec![0.0; x.len()], vec![f32::NAN; x.len()]);
        vitped::reference::unary::unary(f, &x, &mut want);
        fast(f, &x, &mut got);
        let worst = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()));
        let worst = worst.fold(0f32, f32::max);
        assert!(worst <= 1e-6, "{f:?}: {worst:e}");
    }
    for width in [1, 7, 8, 11, 16, 17, 33, 100] {
        let x = rng.vec_uniform(width * 13, 20.0);
        let (mut want, mut got) = (vec![0.0; x.len()], vec![f32::NAN; x.len()]);
        softmax_reference(&x, &mut want, width);
        softmax_rows(&x, &mut got, width);
        let e = common::max_rel_err(&got, &want);
        assert!(e <= 1e-5, "softmax over {width}: {e:e}");
    }
}

#[test]
fn the_fast_exp_and_gelu_match_libm_and_the_reference() {
    let mut worst_exp = 0f64;
    let mut worst_gelu = 0f32;
    for i in 0..=200_000 {
        let x = -87.0 + 175.0 * i as f32 / 200_000.0;
        let want = (x as f64).exp();
        let got = vitped::cpu::unary::exp_fast(x) as f64;
        worst_exp = worst_exp.max((got - want).abs() / want);
        let g = -10.0 + 20.0 * i as f32 / 200_000.0;
        worst_gelu = worst_gelu.max(
            (vitped::cpu::unary::gelu_erf_fast(g) - vitped::reference::unary::gelu_erf(g)).abs(),
        );
    }
    assert!(worst_exp <= 3e-7, "exp_fast: relative error {worst_exp:e}");
    assert!(
        worst_gelu <= 1e-6,
        "gelu_erf_fast: {worst_gelu:e} from the reference"
    );
    assert_eq!(
        vitped::cpu::unary::exp_fast(-200.0),
        vitped::cpu::unary::exp_fast(-87.3)
    );
    assert!(vitped::cpu::unary::exp_fast(200.0).is_finite());
    // 0 at 0, and GELU(x) − x/2 = (x/2)·erf(x/√2) is even.
    assert_eq!(vitped::cpu::unary::gelu_erf_fast(0.0), 0.0);
    let (a, b) = (
        vitped::cpu::unary::gelu_erf_fast(1.3),
        vitped::cpu::unary::gelu_erf_fast(-1.3),
    );
    assert!(((a - 0.65) - (b + 0.65)).abs() < 1e-6);
}

#[test]
fn the_fast_positions_match_the_reference() {
    let mut rng = vitped::rng::Rng::new(5);
    for &(groups, tokens, width) in &[(1, 1, 2), (3, 7, 6), (2, 197, 32), (33, 15, 64)] {
        let x = rng.vec_uniform(groups * tokens * width, 1.0);
        let table = rng.vec_uniform(tokens * width, 1.0);
        for t in [None, Some(&table[..])] {
            let (mut want, mut got) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            add_positions::add_positions(&x, t, &mut want, [groups, tokens, width]);
            vitped::cpu::add_positions::add_positions_fast(&x, t, &mut got, tokens, width);
            assert_eq!(
                got,
                want,
                "{groups}x{tokens}x{width}, table {}",
                t.is_some()
            );
        }
    }
}

#[test]
fn conv2d_by_hand() {
    use std::sync::Arc;
    use vitped::graph::Graph;
    use vitped::ops::{Conv2d, ConvActivation};
    use vitped::runtime::backend::Backend;
    // One 3x3 single-channel image, a 2x2 kernel of ones with stride 1, one
    // zero row and column of padding on top and left: each output is the sum
    // of the 2x2 window ending at it.
    let mut g = Graph::default();
    let x = g.input("x", vec![1, 3, 3, 1]);
    let w = g.constant("w", vec![1, 2, 2, 1], Arc::new(vec![1.0; 4]));
    let b = g.constant("b", vec![1], Arc::new(vec![0.5]));
    let y = g.temp("y", vec![1, 3, 3, 1]);
    g.push(Conv2d {
        x,
        w,
        bias: Some(b),
        y,
        batch: 1,
        height: 3,
        width: 3,
        cin: 1,
        cout: 1,
        kernel: [2, 2],
        stride: [1, 1],
        pad: [1, 1, 0, 0],
        groups: 1,
        act: ConvActivation::LeakyRelu(0.5),
    })
    .unwrap();
    let image = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, -40.0];
    let mut plan = Backend::cpu().plan(&g, &[y]).unwrap();
    plan.write_input(x, &image).unwrap();
    plan.run().unwrap();
    // Windows: [1], [1,2], [2,3] / [1,4], [1,2,4,5], [2,3,5,6] / [4,7], [4,5,7,8], [5,6,8,-40].
    let want = [
        1.5,
        3.5,
        5.5,
        5.5,
        12.5,
        16.5,
        11.5,
        24.5,
        0.5 * (-21.0 + 0.5),
    ];
    // The plan runs the im2col + GEMM path; the reference gives the same.
    assert_eq!(plan.read(y).unwrap(), &want);
    let vitped::ops::Op::Conv2d(op) = &g.ops[0] else {
        unreachable!()
    };
    let mut got = [0.0; 9];
    vitped::reference::conv2d::conv2d(op, &image, &[1.0; 4], Some(&[0.5]), &mut got);
    assert_eq!(got, want);
}

/// The im2col + GEMM convolution against the reference: 1×1 (the pointwise
/// shortcut), 3×3 at stride 1 and 2, uneven padding, several images, and
/// blocks that do not divide the output.
#[test]
fn the_im2col_conv_matches_the_reference_at_odd_shapes() {
    use vitped::ops::ConvActivation as A;
    let mut rng = vitped::rng::Rng::new(5);
    for &(b, h, w, cin, cout, k, s, pad, act) in &[
        (1, 1, 1, 1, 1, 1, 1, [0, 0, 0, 0], A::None),
        (2, 7, 5, 3, 7, 3, 1, [1, 1, 1, 1], A::LeakyRelu(0.1)),
        (1, 33, 19, 8, 33, 3, 2, [0, 0, 1, 1], A::Relu),
        (3, 13, 11, 12, 5, 1, 1, [0, 0, 0, 0], A::Silu),
        (1, 64, 70, 16, 24, 3, 1, [1, 1, 1, 1], A::None),
        (1, 9, 9, 5, 4, 1, 2, [0, 0, 0, 0], A::None),
        (1, 17, 13, 4, 9, 3, 2, [0, 0, 1, 1], A::Relu6),
    ] {
        let op = common::conv_op([b, h, w, cin, cout], [k, k], s, pad, 1, true, act);
        let [oh, ow] = op.out_size();
        let x = rng.vec_uniform(b * h * w * cin, 1.0);
        let wt = rng.vec_uniform(cout * k * k * cin, 0.5);
        let bias = rng.vec_uniform(cout, 0.5);
        let (mut want, mut got) = (vec![0.0; b * oh * ow * cout], vec![0.0; b * oh * ow * cout]);
        vitped::reference::conv2d::conv2d(&op, &x, &wt, Some(&bias), &mut want);
        let packed = packings(&wt, cout, k * k * cin);
        for wf in weight_forms(&wt, &packed) {
            got.fill(f32::NAN);
            vitped::cpu::conv2d::conv2d_gemm(&op, &x, wf, Some(&bias), &mut got);
            let e = common::max_rel_err(&got, &want);
            assert!(
                e <= 1e-5,
                "{b}x{h}x{w}x{cin}->{cout} k{k} s{s} {pad:?} {act:?} {wf:?}: {e:e}"
            );
        }
    }
}

/// The depthwise fast path against the reference: 3×3 and 5×5, stride 1
/// and 2, TF-"SAME" uneven padding, with and without bias, every
/// activation, ReLU6 reaching its clamp, channel counts no vector width divides, a batch large enough
/// to run in parallel.
#[test]
fn the_depthwise_conv_matches_the_reference_at_odd_shapes() {
    use vitped::ops::ConvActivation as A;
    let mut rng = vitped::rng::Rng::new(9);
    for &(b, h, w, c, k, s, pad, bias, act) in &[
        (1, 1, 1, 2, 1, 1, [0, 0, 0, 0], true, A::None),
        (2, 7, 5, 3, 3, 1, [1, 1, 1, 1], true, A::Relu6),
        (1, 33, 19, 13, 3, 2, [0, 0, 1, 1], false, A::None),
        (3, 24, 24, 96, 3, 1, [1, 1, 1, 1], true, A::Relu6),
        (1, 13, 11, 17, 5, 2, [1, 2, 2, 1], true, A::LeakyRelu(0.1)),
        (1, 9, 8, 40, 3, 1, [1, 1, 1, 1], true, A::Relu),
        (2, 6, 5, 7, 3, 2, [0, 1, 1, 0], false, A::Silu),
        // 113 channels: a block of 64 lanes, one of 32, one of 16, one alone;
        // on explicit vectors, seven of 16 and one overlapping the seventh.
        (1, 5, 6, 113, 3, 1, [1, 1, 1, 1], true, A::None),
        // 24 channels (one vector of 16 and an overlapping one), rows of
        // four-pixel groups and a remainder; stride 2 with TF's uneven padding.
        (1, 12, 23, 24, 3, 1, [1, 1, 1, 1], true, A::Relu6),
        (2, 11, 30, 144, 3, 2, [0, 0, 1, 1], true, A::Relu6),
        (1, 9, 14, 8, 3, 1, [1, 1, 1, 1], false, A::LeakyRelu(0.2)),
        // A per-channel scale and shift (1×1), and a 1×1 with padding.
        (2, 4, 5, 3, 1, 1, [0, 0, 0, 0], true, A::None),
        // 63 pixels: three lines of 16 and 15 left, no bias, clamped.
        (1, 7, 9, 3, 1, 1, [0, 0, 0, 0], false, A::Relu6),
        (1, 4, 5, 20, 1, 1, [1, 0, 0, 1], true, A::Relu),
    ] {
        let op = common::conv_op([b, h, w, c, c], [k, k], s, pad, c, bias, act);
        let [oh, ow] = op.out_size();
        let x = rng.vec_uniform(b * h * w * c, 8.0);
        let wt = rng.vec_uniform(c * k * k, 1.0);
        let bv = rng.vec_uniform(c, 0.5);
        let bias = bias.then_some(bv.as_slice());
        let (mut want, mut got) = (vec![0.0; b * oh * ow * c], vec![0.0; b * oh * ow * c]);
        vitped::reference::conv2d::conv2d(&op, &x, &wt, bias, &mut want);
        for isa in vitped::cpu::gemm::Isa::ALL
            .into_iter()
            .filter(|i| i.available())
        {
            got.fill(f32::NAN);
            vitped::cpu::depthwise::depthwise_on(isa, &op, &x, &wt, bias, &mut got);
            let e = common::max_rel_err(&got, &want);
            assert!(
                e <= 1e-5,
                "{b}x{h}x{w}x{c} k{k} s{s} {pad:?} {act:?} {isa:?}: {e:e}"
            );
        }
        if act == A::Relu6 {
            assert!(want.contains(&6.0), "ReLU6's clamp was not reached");
        }
    }
}

#[test]
fn pool_and_resize_by_hand() {
    use vitped::graph::Graph;
    use vitped::ops::{MaxPool2d, Resize2d, ResizeMode};
    use vitped::runtime::backend::Backend;
    let run = |g: &Graph, x: usize, input: &[f32], y: usize| {
        let mut plan = Backend::cpu().plan(g, &[y]).unwrap();
        plan.write_input(x, input).unwrap();
        plan.run().unwrap();
        plan.read(y).unwrap().to_vec()
    };
    // 2x2 max-pool, stride 1, of a 3x3 image.
    let mut g = Graph::default();
    let x = g.input("x", vec![1, 3, 3, 1]);
    let y = g.temp("y", vec![1, 2, 2, 1]);
    g.push(MaxPool2d {
        x,
        y,
        batch: 1,
        height: 3,
        width: 3,
        channels: 1,
        kernel: [2, 2],
        stride: [1, 1],
        pad: [0; 4],
    })
    .unwrap();
    assert_eq!(
        run(&g, x, &[1.0, 5.0, 2.0, 4.0, 3.0, 9.0, 0.0, 8.0, 7.0], y),
        [5.0, 9.0, 8.0, 9.0]
    );
    // A row of two pixels [0, 1] to four: TF's half-pixel centres sample at
    // −0.25, 0.25, 0.75, 1.25 → 0, 0.25, 0.75, 1 (clamped at the edges).
    for (mode, want) in [
        (ResizeMode::Bilinear, [0.0, 0.25, 0.75, 1.0]),
        (ResizeMode::Nearest, [0.0, 0.0, 1.0, 1.0]),
    ] {
        let mut g = Graph::default();
        let x = g.input("x", vec![1, 1, 2, 1]);
        let y = g.temp("y", vec![1, 1, 4, 1]);
        g.push(Resize2d {
            x,
            y,
            batch: 1,
            height: 1,
            width: 2,
            channels: 1,
            out: [1, 4],
            mode,
        })
        .unwrap();
        assert_eq!(run(&g, x, &[0.0, 1.0], y), want, "{mode:?}");
    }
}

#[test]
fn softmax_by_hand() {
    use vitped::graph::Graph;
    use vitped::runtime::backend::Backend;
    let mut g = Graph::default();
    let x = g.input("x", vec![2, 2]);
    let y = g.temp("y", vec![2, 2]);
    g.push(vitped::ops::Softmax {
        x,
        y,
        rows: 2,
        width: 2,
    })
    .unwrap();
    let mut plan = Backend::cpu().plan(&g, &[y]).unwrap();
    // softmax([0, ln 3]) = [1/4, 3/4]; a huge row must not overflow.
    plan.write_input(x, &[0.0, 3f32.ln(), 1000.0, 1000.0])
        .unwrap();
    plan.run().unwrap();
    let got = plan.read(y).unwrap();
    for (g, w) in got.iter().zip([0.25, 0.75, 0.5, 0.5]) {
        close(*g, w, "softmax");
    }
}

/// The row-wise max-pool and resize against their references, exactly:
/// windows that pad on every side (one all padding), strides past the
/// kernel, channel counts no vector width divides, up- and down-sampling in
/// both modes, and images large enough to run in parallel.
#[test]
fn the_pooling_and_resize_fast_paths_equal_the_references() {
    use vitped::cpu::pool_fast;
    use vitped::ops::{MaxPool2d, Resize2d, ResizeMode};
    let mut rng = vitped::rng::Rng::new(11);
    for &(b, h, w, c, k, s, pad) in &[
        (1, 1, 1, 1, 1, 1, [0, 0, 0, 0]),
        (2, 7, 5, 3, 3, 2, [1, 1, 1, 1]),
        (1, 3, 4, 5, 2, 3, [2, 0, 0, 2]),
        (3, 52, 52, 96, 3, 2, [0, 0, 1, 1]),
    ] {
        let op = MaxPool2d {
            x: 0,
            y: 1,
            batch: b,
            height: h,
            width: w,
            channels: c,
            kernel: [k, k],
            stride: [s, s],
            pad,
        };
        let [oh, ow] = op.out_size();
        let x = rng.vec_uniform(b * h * w * c, 8.0);
        let (mut want, mut got) = (vec![0.0; b * oh * ow * c], vec![1.0; b * oh * ow * c]);
        vitped::reference::pool_resize::max_pool(&op, &x, &mut want);
        pool_fast::max_pool(&op, &x, &mut got);
        assert_eq!(got, want, "max-pool {b}x{h}x{w}x{c} k{k} s{s} {pad:?}");
    }
    for &(b, h, w, c, out) in &[
        (1, 1, 1, 3, [2, 3]),
        (2, 13, 11, 7, [26, 22]),
        (1, 52, 52, 96, [26, 26]),
        (2, 9, 17, 5, [4, 33]),
        // RGB frames down to a detector's input (the unrolled 3-channel rows).
        (2, 23, 31, 3, [13, 17]),
    ] {
        for mode in [ResizeMode::Nearest, ResizeMode::Bilinear] {
            let op = Resize2d {
                x: 0,
                y: 1,
                batch: b,
                height: h,
                width: w,
                channels: c,
                out,
                mode,
            };
            let x = rng.vec_uniform(b * h * w * c, 8.0);
            let len = b * out[0] * out[1] * c;
            let (mut want, mut got) = (vec![0.0; len], vec![1.0; len]);
            vitped::reference::pool_resize::resize(&op, &x, &mut want);
            pool_fast::resize(&op, &x, &mut got);
            assert_eq!(got, want, "resize {b}x{h}x{w}x{c} to {out:?} {mode:?}");
        }
    }
}

/// The Winograd F(2×2, 3×3) convolution against the reference, on every
/// instruction set this CPU runs: odd output sizes (tiles half outside the
/// map), maps smaller than one tile, padding on one side only and none,
/// channels that fill no panel or lane group (8, 13, 17, 33), more tiles
/// than one block and fewer than one micro-kernel tile, no bias, each
/// activation.
#[test]
fn the_winograd_conv_matches_the_reference_at_odd_shapes() {
    use vitped::cpu::winograd::{applies, conv2d_winograd, Tiling};
    use vitped::ops::ConvActivation as A;
    let mut rng = vitped::rng::Rng::new(13);
    let isas = isas();
    for &(b, h, w, cin, cout, pad, bias, act) in &[
        (1, 1, 1, 8, 8, [1, 1, 1, 1], true, A::None),
        (2, 7, 9, 13, 33, [1, 1, 1, 1], true, A::LeakyRelu(0.1)),
        (1, 5, 6, 17, 16, [0, 0, 0, 0], false, A::Relu6),
        (1, 23, 21, 33, 17, [0, 1, 2, 1], true, A::Relu),
        (3, 4, 3, 8, 40, [2, 0, 1, 2], true, A::Silu),
        (1, 30, 28, 64, 24, [1, 1, 1, 1], true, A::LeakyRelu(0.1)),
        // 57 channels: a step of 32 lanes, one of 16, one of 8 and one alone.
        (1, 9, 10, 57, 20, [1, 1, 1, 1], true, A::Relu),
    ] {
        let op = common::conv_op([b, h, w, cin, cout], [3, 3], 1, pad, 1, bias, act);
        assert!(applies(&op));
        let [oh, ow] = op.out_size();
        let x = rng.vec_uniform(b * h * w * cin, 4.0);
        let wt = rng.vec_uniform(cout * 9 * cin, 1.0);
        let bv = rng.vec_uniform(cout, 0.5);
        let bias = bias.then_some(bv.as_slice());
        let mut want = vec![0.0; b * oh * ow * cout];
        vitped::reference::conv2d::conv2d(&op, &x, &wt, bias, &mut want);
        let runs = [Tiling::F2, Tiling::F4]
            .into_iter()
            .flat_map(|t| isas.iter().map(move |i| (t, *i)));
        for (tiling, isa) in runs {
            let mut got = vec![f32::NAN; want.len()];
            conv2d_winograd(&op, &x, &wt, bias, &mut got, (tiling, isa));
            // Against the largest output: F(4×4)'s transforms scale by up
            // to 8 and 1/24, so its rounding reaches about 5e-6 of it
            // (F(2×2)'s 1e-6); one tap wrong is off by about 1e-2.
            let scale = want.iter().fold(1f32, |m, v| m.max(v.abs()));
            let e = common::max_abs_err(&got, &want) / scale;
            assert!(
                e <= 2e-5,
                "{tiling:?} {isa:?} {b}x{h}x{w}x{cin}->{cout} {pad:?} {act:?}: {e:e}"
            );
        }
    }
}

/// The indirect-GEMM convolution against the reference, on every
/// instruction set this CPU runs: output channels that fill no panel or
/// leave a tail, pixel counts no tile divides, 3 and 17 input channels,
/// square and oblong kernels, strides, TF-"SAME" uneven padding (windows
/// all padding included), a strided 1×1, no bias, each activation.
#[test]
fn the_indirect_conv_matches_the_reference_at_odd_shapes() {
    use vitped::cpu::conv_indirect::conv2d_indirect;
    use vitped::ops::ConvActivation as A;
    let mut rng = vitped::rng::Rng::new(12);
    let isas = isas();
    for &(b, h, w, cin, cout, k, s, pad, bias, act) in &[
        (1, 1, 1, 3, 5, [3, 3], 1, [1, 1, 1, 1], true, A::None),
        (
            2,
            7,
            9,
            3,
            33,
            [3, 3],
            2,
            [0, 0, 1, 1],
            true,
            A::LeakyRelu(0.1),
        ),
        (1, 13, 11, 17, 124, [5, 3], 1, [2, 1, 2, 1], false, A::Relu6),
        (1, 10, 10, 16, 32, [1, 1], 2, [0, 0, 0, 0], true, A::Relu),
        (3, 5, 4, 8, 17, [3, 3], 1, [3, 3, 3, 3], true, A::Silu),
    ] {
        let op = common::conv_op([b, h, w, cin, cout], k, s, pad, 1, bias, act);
        let [oh, ow] = op.out_size();
        let x = rng.vec_uniform(b * h * w * cin, 4.0);
        let wt = rng.vec_uniform(cout * k[0] * k[1] * cin, 1.0);
        let bv = rng.vec_uniform(cout, 0.5);
        let bias = bias.then_some(bv.as_slice());
        let mut want = vec![0.0; b * oh * ow * cout];
        vitped::reference::conv2d::conv2d(&op, &x, &wt, bias, &mut want);
        for &isa in &isas {
            let mut got = vec![f32::NAN; want.len()];
            conv2d_indirect(&op, &x, &wt, bias, &mut got, isa);
            let e = common::max_rel_err(&got, &want);
            // Up to 255 products of up to 4 summed in another order than
            // the reference's (panels, FMA): rounding alone reaches 2e-5.
            assert!(
                e <= 1e-4,
                "{isa:?} {b}x{h}x{w}x{cin}->{cout} k{k:?} s{s} {pad:?} {act:?}: {e:e}"
            );
        }
    }
}

/// The crop-and-resize fast path against the reference, to the bit: crops
/// shrunk and enlarged, of one pixel, at the frame's edges, from two
/// frames, into target rectangles that leave margins, and one with a grey
/// rectangle (the reference's per-pixel path).
#[test]
fn the_fast_crops_equal_the_reference() {
    use vitped::ops::{CropResize, CropRow, CROP_ROW};
    let (h, w, size) = (37, 53, 24);
    let mut rng = vitped::rng::Rng::new(11);
    let frames = rng.vec_uniform(2 * h * w * 3, 1.0);
    let row = |frame, src, dst, grey| CropRow {
        frame,
        src,
        dst,
        grey,
    };
    let cases = [
        vec![row(0, [3, 4, 40, 30], [0, 0, 24, 24], None)],
        vec![
            row(1, [0, 0, 7, 5], [2, 3, 19, 13], None),
            row(0, [50, 30, 3, 7], [0, 0, 24, 24], None),
            row(1, [52, 36, 1, 1], [5, 5, 3, 2], None),
            row(0, [0, 0, 53, 37], [0, 4, 24, 17], None),
        ],
        vec![
            row(0, [10, 10, 20, 20], [0, 0, 24, 24], None),
            row(1, [5, 2, 30, 30], [0, 0, 24, 24], Some([12, 8, 20, 25])),
        ],
    ];
    for crops in cases {
        let op = CropResize {
            frames: 0,
            table: 1,
            y: 2,
            frame_count: 2,
            height: h,
            width: w,
            crops: crops.len(),
            size,
        };
        let table: Vec<f32> = crops.iter().flat_map(|c| c.encode()).collect();
        assert_eq!(table.len(), crops.len() * CROP_ROW);
        let n = crops.len() * size * size * 3;
        let mut want = vec![0.0; n];
        vitped::reference::crop_resize::crop_resize(&op, &frames, &table, &mut want);
        let mut got = vec![f32::NAN; n];
        vitped::cpu::crop_resize::crop_resize(&op, &frames, &table, &mut got);
        assert!(
            got.iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{crops:?}"
        );
        assert!(want.iter().any(|&v| v != 0.0));
    }
}
