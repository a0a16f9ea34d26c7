//! Shared by the test files: the GPU context (a missing adapter fails the
//! test with the install hint; it never skips) and the comparison of the
//! GPU and the fast CPU backend with the reference backend.
#![allow(dead_code)]

use std::sync::{Arc, OnceLock};

use vitped::gpu::{AdapterRequest, GpuContext, KernelFamily};
use vitped::graph::Graph;
use vitped::ops::ValueId;
use vitped::{Backend, PlanOptions};

pub fn gpu() -> Arc<GpuContext> {
    static CTX: OnceLock<Arc<GpuContext>> = OnceLock::new();
    CTX.get_or_init(|| match GpuContext::new(&AdapterRequest::default()) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("GPU tests need an adapter: {e}"),
    })
    .clone()
}

/// `backend` planning graphs as written (no pass rewrites them), with the
/// GPU kernel family `kernels` (None: by adapter).
pub fn as_written(backend: Backend, kernels: Option<KernelFamily>) -> Backend {
    backend.with_options(PlanOptions {
        kernels,
        fold_norms: false,
        ..PlanOptions::default()
    })
}

/// Runs the graph's inputs (in declaration order) on `backend` planned as
/// written, and returns the values of `out`.
pub fn run_on(
    backend: Backend,
    graph: &Graph,
    inputs: &[Vec<f32>],
    out: ValueId,
    variant: Option<KernelFamily>,
) -> Vec<f32> {
    let mut plan = as_written(backend, variant)
        .plan(graph, &[out])
        .expect("plan");
    for ((_, id), data) in graph.inputs.iter().zip(inputs) {
        plan.write_input(*id, data).expect("write input");
    }
    plan.run().expect("run");
    plan.read(out).expect("read").to_vec()
}

/// How far the fast CPU backend may stray from the reference in
/// `run_both` (max |a - b| / max(1, |b|)).
pub const FAST_CPU_TOL: f32 = 1e-4;

/// Runs the graph on the reference, fast CPU and GPU backends; holds the
/// fast CPU to the reference (`FAST_CPU_TOL`) and returns (reference, gpu)
/// values of `out` for the caller to hold the GPU to the reference.
pub fn run_both(
    graph: &Graph,
    inputs: &[Vec<f32>],
    out: ValueId,
    variant: Option<KernelFamily>,
) -> (Vec<f32>, Vec<f32>) {
    let reference = run_on(Backend::reference(), graph, inputs, out, None);
    let cpu = run_on(Backend::cpu(), graph, inputs, out, None);
    let e = max_rel_err(&cpu, &reference);
    assert!(
        e <= FAST_CPU_TOL,
        "the fast CPU backend strays {e:e} from the reference (tolerance {FAST_CPU_TOL:e})"
    );
    let gpu = run_on(Backend::gpu(gpu()), graph, inputs, out, variant);
    (reference, gpu)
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

/// The whole single-layer LSTM (the input projection, then the recurrence):
/// `x [batch, steps, in]`, `w_ih [4h, in]`, `w_hh [4h, h]`, `bias [4h]`.
pub fn lstm(
    x: &[f32],
    w_ih: &[f32],
    w_hh: &[f32],
    bias: &[f32],
    batch: usize,
    steps: usize,
    hidden: usize,
) -> Vec<f32> {
    let input = x.len() / (batch * steps);
    let mut xproj = vec![0.0; batch * steps * 4 * hidden];
    vitped::reference::linear::linear(
        x,
        w_ih,
        Some(bias),
        &mut xproj,
        input,
        4 * hidden,
        vitped::ops::Activation::None,
    );
    let mut y = vec![0.0; batch * hidden];
    vitped::cpu::lstm_recurrent::lstm_recurrent(&xproj, w_hh, &mut y, steps, hidden);
    y
}

/// A convolution reading value 0 through weight 1 (bias 2 where `bias`)
/// into value 3: `[batch, height, width, cin, cout]`, a square stride.
pub fn conv_op(
    [batch, height, width, cin, cout]: [usize; 5],
    kernel: [usize; 2],
    stride: usize,
    pad: [usize; 4],
    groups: usize,
    bias: bool,
    act: vitped::ops::ConvActivation,
) -> vitped::ops::Conv2d {
    vitped::ops::Conv2d {
        x: 0,
        w: 1,
        bias: bias.then_some(2),
        y: 3,
        batch,
        height,
        width,
        cin,
        cout,
        kernel,
        stride: [stride, stride],
        pad,
        groups,
        act,
    }
}

/// The largest absolute difference, infinite where one side is NaN and
/// the other is not.
pub fn max_abs_err(got: &[f32], want: &[f32]) -> f32 {
    max_err_over(got, want, |_| 1.0)
}

/// max |a - b| / max(1, |b|): the error measure most tolerances here use.
pub fn max_rel_err(got: &[f32], want: &[f32]) -> f32 {
    max_err_over(got, want, |w| w.abs().max(1.0))
}

/// The largest |a - b| / `scale(b)`, infinite where one side is NaN and
/// the other is not.
fn max_err_over(got: &[f32], want: &[f32], scale: impl Fn(f32) -> f32) -> f32 {
    assert_eq!(got.len(), want.len(), "length mismatch");
    got.iter()
        .zip(want)
        .map(|(g, w)| {
            if g.is_nan() != w.is_nan() {
                f32::INFINITY
            } else {
                (g - w).abs() / scale(*w)
            }
        })
        .fold(0.0, f32::max)
}

pub fn assert_close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    let e = max_rel_err(got, want);
    assert!(e <= tol, "{what}: max error {e:e} over tolerance {tol:e}");
}

/// The full JAAD annotations: the folder `VITPED_JAAD` names (default
/// ../shared/jaad). Missing, the test fails loudly and says how to get it.
pub fn jaad_dir() -> std::path::PathBuf {
    let dir = std::env::var("VITPED_JAAD")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| {
            std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/jaad"))
        });
    assert!(
        dir.join("annotations").is_dir(),
        "JAAD annotations not found at {} — this test did NOT run. Clone the dataset's public repository \
         (ykotseruba/JAAD) and set VITPED_JAAD to it.",
        dir.display()
    );
    dir
}

/// Runs the `vitped` binary: (success, stdout, stderr). A panic is a test failure.
pub fn vitped(args: &[&str]) -> (bool, String, String) {
    vitped_env(args, &[])
}

/// As [`vitped`], from the repository root, with `env` set.
pub fn vitped_env(args: &[&str], env: &[(&str, &str)]) -> (bool, String, String) {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"));
    cmd.args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().expect("run vitped");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        !stderr.contains("panicked"),
        "vitped {args:?} panicked:\n{stderr}"
    );
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        stderr,
    )
}

/// A path `name` in a temporary folder of its own, removed with everything
/// in it when the `Tmp` is dropped (at the end of the test that made it,
/// failed or not), so test runs leave nothing behind.
pub struct Tmp {
    path: std::path::PathBuf,
    dir: std::path::PathBuf,
}

impl std::ops::Deref for Tmp {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.path
    }
}

impl AsRef<std::path::Path> for Tmp {
    fn as_ref(&self) -> &std::path::Path {
        &self.path
    }
}

impl AsRef<std::ffi::OsStr> for Tmp {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.path.as_os_str()
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A fresh [`Tmp`] path (its folder made, `name` itself not).
pub fn tmp(name: &str) -> Tmp {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("vitped-test-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    Tmp {
        path: dir.join(name),
        dir,
    }
}

/// Runs the `vitped` binary, which must fail with every needle in its
/// stderr; returns the stderr.
pub fn fails_with(args: &[&str], needles: &[&str]) -> String {
    let (ok, out, err) = vitped(args);
    assert!(!ok, "vitped {args:?} should fail; stdout:\n{out}");
    for n in needles {
        assert!(
            err.contains(n),
            "vitped {args:?}: error should mention `{n}`:\n{err}"
        );
    }
    err
}

/// A path as the `&str` argument the binary takes.
pub fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

/// The bbox-only preset with seed-1 random weights, in a [`Tmp`] of its own.
pub fn bbox_model() -> Tmp {
    let p = tmp("bbox.safetensors");
    vitped::Model::init(include_str!("../../weights/configs/bbox-only.json"), 1)
        .unwrap()
        .save(&p)
        .unwrap();
    p
}
