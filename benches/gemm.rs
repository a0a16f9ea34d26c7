//! Which CPU matmul the linear layer should run on, measured on the models'
//! own shapes in vitped's layout (`y [m, n] = x [m, k] · w [n, k]ᵀ`), one
//! thread each, interleaved round by round: the `gemm` crate,
//! `matrixmultiply`'s sgemm (what weights the plan does not pack go
//! through), a tinyBLAS-style kernel written here (4 × 4 outputs per step
//! from 8 AVX2 loads, dot-product form), and `cpu::gemm`'s micro-kernels
//! on a weight packed beforehand, as a plan packs it (what the plans run).
//! Each result is checked against the reference linear layer first.
//! `cargo bench --bench gemm` (`VITPED_ROUNDS`).

mod common;

use std::time::Instant;

use vitped::cpu::linear::sgemm_nt;
use vitped::ops::Activation;
use vitped::reference::linear::linear;
use vitped::rng::Rng;

/// `y = x · wᵀ` with the `gemm` crate on one thread (wᵀ read through strides).
fn gemm_crate(x: &[f32], w: &[f32], y: &mut [f32], m: usize, k: usize, n: usize) {
    assert!(x.len() >= m * k && w.len() >= n * k && y.len() >= m * n);
    // SAFETY: x is m×k row-major, w is n×k row-major read as k×n with
    // strides (1, k), y is m×n row-major; the slices hold those sizes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            y.as_mut_ptr(),
            1,
            n as isize,
            false,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr(),
            k as isize,
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// tinyBLAS-style: for each 4×4 block of y, 16 accumulators of 8 lanes
/// over k (4 x rows and 4 w rows loaded per 8 values of k), summed across
/// lanes at the end; edges and the k tail in scalar code.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tiny_avx2(x: &[f32], w: &[f32], y: &mut [f32], m: usize, k: usize, n: usize) {
    use std::arch::x86_64::*;
    unsafe fn hsum(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }
    let k8 = k / 8 * 8;
    let dot = |i: usize, j: usize| -> f32 {
        x[i * k..(i + 1) * k]
            .iter()
            .zip(&w[j * k..(j + 1) * k])
            .map(|(a, b)| a * b)
            .sum()
    };
    let (m4, n4) = (m / 4 * 4, n / 4 * 4);
    for i in (0..m4).step_by(4) {
        for j in (0..n4).step_by(4) {
            let mut acc = [_mm256_setzero_ps(); 16];
            let mut p = 0;
            while p < k8 {
                let xs = [0, 1, 2, 3].map(|r| _mm256_loadu_ps(x.as_ptr().add((i + r) * k + p)));
                let ws = [0, 1, 2, 3].map(|c| _mm256_loadu_ps(w.as_ptr().add((j + c) * k + p)));
                for r in 0..4 {
                    for c in 0..4 {
                        acc[r * 4 + c] = _mm256_fmadd_ps(xs[r], ws[c], acc[r * 4 + c]);
                    }
                }
                p += 8;
            }
            for r in 0..4 {
                for c in 0..4 {
                    let mut s = hsum(acc[r * 4 + c]);
                    for q in k8..k {
                        s += x[(i + r) * k + q] * w[(j + c) * k + q];
                    }
                    y[(i + r) * n + j + c] = s;
                }
            }
        }
        for j in n4..n {
            for r in 0..4 {
                y[(i + r) * n + j] = dot(i + r, j);
            }
        }
    }
    for i in m4..m {
        for j in 0..n {
            y[i * n + j] = dot(i, j);
        }
    }
}

fn tiny(x: &[f32], w: &[f32], y: &mut [f32], m: usize, k: usize, n: usize) {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { tiny_avx2(x, w, y, m, k, n) };
    }
    linear(x, w, None, y, k, n, Activation::None);
}

type Kernel = fn(&[f32], &[f32], &mut [f32], usize, usize, usize);

/// A kernel or a closure over a packed weight.
trait KernelFn: Fn(&[f32], &[f32], &mut [f32], usize, usize, usize) {}
impl<F: Fn(&[f32], &[f32], &mut [f32], usize, usize, usize)> KernelFn for F {}

fn main() {
    let rounds = common::rounds(3);
    let kernels: [(&str, Kernel); 3] = [
        ("gemm", gemm_crate),
        ("matrixmultiply", sgemm_nt),
        ("tinyblas-style", tiny),
    ];
    let names = [kernels[0].0, kernels[1].0, kernels[2].0, "vitped packed"];
    // (what, m, k, n): batch-1 and batch-32 shapes of the presets.
    let shapes = [
        ("bbox-only b1 qkv", 15, 32, 96),
        ("bbox-only b32 fc1", 480, 32, 64),
        ("small-multimodal b1 patch embed", 392, 1536, 64),
        ("small-multimodal b1 qkv", 392, 64, 192),
        ("small-multimodal b32 fc1", 12544, 64, 128),
        ("spatiotemporal-224 qkv", 1568, 192, 576),
        ("spatiotemporal-224 fc2", 1568, 768, 192),
    ];
    println!("one thread each; GFLOP/s, best of 5 runs, {rounds} rounds interleaved");
    println!(
        "{:<34} {:>16} {:>16} {:>16} {:>16}",
        "shape (m × k → n)", names[0], names[1], names[2], names[3]
    );
    let mut rng = Rng::new(4);
    for (what, m, k, n) in shapes {
        let x = rng.vec_uniform(m * k, 1.0);
        let w = rng.vec_uniform(n * k, 0.1);
        let mut want = vec![0.0; m * n];
        linear(&x, &w, None, &mut want, k, n, Activation::None);
        let mut y = vec![0.0; m * n];
        let isa = vitped::cpu::gemm::Isa::for_width(n);
        let packed = vitped::cpu::gemm::pack(&w, n, k, isa.tile().1);
        let run_packed = |x: &[f32], _: &[f32], y: &mut [f32], m: usize, k: usize, n: usize| {
            vitped::cpu::gemm::gemm_packed(isa, x, &packed, y, [m, k, n], false)
        };
        let mut best = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
        for _ in 0..rounds {
            let all = kernels.iter().map(|(name, f)| (*name, f as &dyn KernelFn));
            let all = all.chain([("vitped packed", &run_packed as &dyn KernelFn)]);
            for (i, (name, f)) in all.enumerate() {
                let mut t_best = f64::INFINITY;
                for _ in 0..5 {
                    let t = Instant::now();
                    f(&x, &w, &mut y, m, k, n);
                    t_best = t_best.min(t.elapsed().as_secs_f64());
                }
                let err = y
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
                    .fold(0.0f32, f32::max);
                assert!(err < 1e-4, "{name} on {what}: error {err}");
                best[i].push(2.0 * (m * k * n) as f64 / t_best / 1e9);
            }
        }
        let cell = |v: &[f64]| {
            v.iter()
                .map(|g| format!("{g:.0}"))
                .collect::<Vec<_>>()
                .join(" / ")
        };
        println!(
            "{:<34} {:>16} {:>16} {:>16} {:>16}",
            format!("{what} {m}×{k}→{n}"),
            cell(&best[0]),
            cell(&best[1]),
            cell(&best[2]),
            cell(&best[3])
        );
    }
}
