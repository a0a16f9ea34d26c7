//! The device flags every command that runs a model takes, and the backends
//! they make: the one place where flags and `VITPED_*` variables become
//! [`PlanOptions`].

use std::sync::Arc;
use std::time::Duration;

use clap::builder::BoolishValueParser;

use super::BackendArg;
use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::gpu::{AdapterRequest, GpuContext};
use crate::options::{ConvKernel, KernelFamily, PlanOptions, PlanReport};

/// Adapter selection and plan options, shared by every command that runs a model.
#[derive(clap::Args, Clone, Debug)]
pub struct DeviceArgs {
    /// Where to run
    #[arg(long, env = "VITPED_BACKEND", value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// Pick the adapter whose name contains this (e.g. llvmpipe, nvidia)
    #[arg(long, env = "WGPU_ADAPTER_NAME")]
    pub adapter: Option<String>,
    /// How plans are made.
    #[command(flatten)]
    pub plan: PlanArgs,
}

/// How plans are made (`vitped info` prints what each adapter gets).
#[derive(clap::Args, Clone, Debug)]
pub struct PlanArgs {
    /// GPU kernel family for linear layers, LayerNorms and attention; default by adapter (subgroup on software adapters with 8-lane subgroups such as lavapipe, blocked on other software adapters, tiled on hardware GPUs)
    #[arg(long, visible_alias = "linear", env = "VITPED_KERNELS", value_enum)]
    pub kernels: Option<KernelFamily>,
    /// GPU convolution kernel; default by adapter (subgroup on lavapipe, blocked elsewhere)
    #[arg(long, env = "VITPED_CONV", value_enum)]
    pub conv: Option<ConvKernel>,
    /// Store linear-layer weights as f16 on the GPU (arithmetic stays f32)
    #[arg(long, env = "VITPED_F16_WEIGHTS", num_args = 0..=1, default_value = "false",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub f16_weights: bool,
    /// Multiply in f16 in the GPU's linear layers (needs SHADER_F16; sums stay f32; see docs/DECISIONS.md)
    #[arg(long, env = "VITPED_F16_ARITHMETIC", num_args = 0..=1, default_value = "false",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub f16_arithmetic: bool,
    /// Write inputs through mappings where the GPU shares host memory
    #[arg(long, env = "VITPED_MAPPED_INPUTS", num_args = 0..=1, default_value = "true",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub mapped_inputs: bool,
    /// Seconds one GPU run may take before it is an error
    #[arg(
        long,
        env = "VITPED_GPU_TIMEOUT_S",
        default_value_t = 120.0,
        value_name = "SECONDS"
    )]
    pub gpu_timeout: f64,
    /// Fold each LayerNorm into the linear layer it feeds
    #[arg(long, env = "VITPED_FOLD_NORMS", num_args = 0..=1, default_value = "true",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub fold_norms: bool,
    /// Fuse small encoder blocks into one op each (slower on lavapipe)
    #[arg(long, env = "VITPED_FUSED_BLOCKS", num_args = 0..=1, default_value = "false",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub fused_blocks: bool,
    /// Cut a CPU batch into parts, each planned whole, that the threads share out
    #[arg(long, env = "VITPED_CPU_SPLIT", num_args = 0..=1, default_value = "true",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub cpu_split: bool,
    /// Run 3×3 stride-1 convolutions on the CPU by Winograd where it is faster (F(4×4, 3×3) or F(2×2, 3×3) per
    /// layer: 4× or 2.25× fewer multiplies), results within rounding of the direct sum (docs/DECISIONS.md)
    #[arg(long, env = "VITPED_CPU_WINOGRAD", num_args = 0..=1, default_value = "true",
          default_missing_value = "true", value_parser = BoolishValueParser::new(), value_name = "BOOL")]
    pub cpu_winograd: bool,
    /// Parts per thread of a cut CPU batch (each at least 4 samples and 20 MFLOP): more let idle threads take
    /// a busy one's share; 1 is one fixed part per thread
    #[arg(long, env = "VITPED_CPU_PARTS", default_value_t = 4, value_name = "N",
          value_parser = clap::value_parser!(u16).range(1..=64))]
    pub cpu_parts_per_thread: u16,
    /// Print every plan made (backend, options, each op's kernels) to stderr
    #[arg(long)]
    pub show_plan: bool,
}

impl PlanArgs {
    /// The options these flags ask for.
    ///
    /// # Errors
    /// [`Error::Flag`] for a timeout that is not a positive number of seconds.
    pub fn options(&self) -> Result<PlanOptions> {
        if !(self.gpu_timeout.is_finite() && self.gpu_timeout > 0.0 && self.gpu_timeout < 1e9) {
            return Err(Error::flag(
                "--gpu-timeout",
                format!(
                    "must be a positive number of seconds, not {}",
                    self.gpu_timeout
                ),
            ));
        }
        let on_plan: Option<crate::options::PlanHook> = self
            .show_plan
            .then(|| Arc::new(print_plan) as crate::options::PlanHook);
        Ok(PlanOptions {
            kernels: self.kernels,
            conv: self.conv,
            f16_weights: self.f16_weights,
            f16_arithmetic: self.f16_arithmetic,
            mapped_inputs: self.mapped_inputs,
            gpu_timeout: Duration::from_secs_f64(self.gpu_timeout),
            fold_norms: self.fold_norms,
            fused_blocks: self.fused_blocks,
            cpu_split: self.cpu_split,
            cpu_winograd: self.cpu_winograd,
            cpu_parts_per_thread: usize::from(self.cpu_parts_per_thread),
            on_plan,
        })
    }
}

/// `--show-plan`: one block per plan on stderr.
fn print_plan(r: &PlanReport) {
    let mut text = format!("plan on {}: {}\n", r.backend, r.options);
    for (i, (op, kernels)) in r.ops.iter().enumerate() {
        text.push_str(&format!("  {i:>3} {op:<16} {}\n", kernels.join(" + ")));
    }
    eprint!("{text}");
}

impl DeviceArgs {
    /// The GPU request these flags make.
    pub(super) fn request(&self) -> AdapterRequest {
        AdapterRequest {
            backend: self.backend.wgpu(),
            name: self.adapter.clone(),
        }
    }

    /// The CPU backend with these options.
    pub(super) fn cpu(&self) -> Result<Backend> {
        Ok(Backend::cpu().with_options(self.plan.options()?))
    }

    /// A GPU backend on the requested adapter with these options.
    pub(super) fn gpu(&self) -> Result<Backend> {
        let ctx = GpuContext::new(&self.request())?;
        Ok(Backend::gpu(Arc::new(ctx)).with_options(self.plan.options()?))
    }

    /// The GPU unless `--backend cpu`; with no adapter, the CPU backend and a
    /// notice on stderr. With `auto` (the default), a software adapter is
    /// passed over for the CPU backend, with a notice.
    pub(super) fn gpu_or_cpu(&self) -> Result<Backend> {
        let options = self.plan.options()?;
        if self.backend == BackendArg::Cpu {
            return Ok(Backend::cpu().with_options(options));
        }
        let pass_software = self.backend == BackendArg::Auto;
        let (backend, why) = Backend::gpu_or_cpu(&self.request(), options, pass_software);
        if let Some(why) = why {
            eprintln!("notice: {why}");
        }
        Ok(backend)
    }

    /// The backends to run, in order: the GPU first where asked.
    pub(super) fn backends(&self) -> Result<Vec<Backend>> {
        Ok(match self.backend {
            BackendArg::Cpu => vec![self.cpu()?],
            BackendArg::Auto => vec![self.gpu_or_cpu()?],
            BackendArg::Both => vec![self.gpu()?, self.cpu()?],
            _ => vec![self.gpu()?],
        })
    }
}

/// Runs `f` on `backend`; when a GPU fails (lost, timed out, refused the
/// plan), says so and runs it again on the CPU backend, which computes the
/// same, leaving `backend` on the CPU for what follows.
pub(super) fn with_cpu_fallback<T>(
    backend: &mut Backend,
    f: impl Fn(&Backend) -> Result<T>,
) -> Result<T> {
    match f(backend) {
        Err(e) if backend.is_gpu() => {
            eprintln!("notice: the GPU failed: {e}\nnotice: running the CPU backend instead");
            *backend = Backend::cpu().with_options(backend.options.clone());
            f(backend)
        }
        r => r,
    }
}

/// `--batch` between 1 and `limits::MAX_BATCH`.
pub(super) fn check_batch(batch: usize) -> Result<usize> {
    if batch == 0 {
        return Err(Error::flag("--batch", "must be at least 1"));
    }
    crate::limits::at_most(batch, crate::limits::MAX_BATCH, "--batch")
        .map_err(|m| Error::flag("--batch", m))
}
