//! How a graph runs, chosen in one place: [`PlanOptions`] is what a caller
//! asks for (every field may be left to the adapter), [`PlanOptions::resolve`]
//! the one function that turns it and an adapter's [`AdapterFacts`] into the
//! [`Resolved`] choices a plan is made with. `vitped info` prints the same
//! resolution, so what it says is what a plan gets. The library reads no
//! environment variable: the command line maps `VITPED_*` onto these fields.

use std::sync::Arc;
use std::time::Duration;

/// Which kernels compute linear layers, LayerNorms and attention on a GPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum KernelFamily {
    /// 4×4 outputs per invocation, no workgroup memory, one invocation per
    /// LayerNorm row (software adapters: their barriers are costly).
    Blocked,
    /// 64×64 tiles in workgroup memory, a workgroup per LayerNorm row
    /// (hardware GPUs).
    Tiled,
    /// 2×8 outputs per invocation with weights, keys and values handed across
    /// an 8-lane subgroup (software adapters with 8-lane subgroups: lavapipe
    /// on 256-bit SIMD, where every per-lane load is a gather).
    Subgroup,
}

/// Which kernel computes ungrouped convolutions whose input channels are a
/// multiple of 4 (`docs/DETECTOR.md`); the others always run the direct one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum ConvKernel {
    /// Implicit GEMM, 4 pixels × 4 channels per invocation, vec4 loads.
    Blocked,
    /// 2 pixels × 8 channels per invocation, filters shared across an
    /// 8-lane subgroup (lavapipe); small layers still take the blocked one.
    Subgroup,
    /// One output per invocation.
    Direct,
}

/// What a plan reports of itself when [`PlanOptions::on_plan`] is set.
#[derive(Clone, Debug)]
pub struct PlanReport {
    /// `cpu`, or `gpu: ` and the adapter.
    pub backend: String,
    /// The choices the plan was made with.
    pub options: Resolved,
    /// Each op of the planned graph: its name and the kernels it runs
    /// (GPU: pipeline names; CPU: the op's own name).
    pub ops: Vec<(String, Vec<&'static str>)>,
}

/// Called with every plan a backend makes (e.g. `--show-plan` prints it).
pub type PlanHook = Arc<dyn Fn(&PlanReport) + Send + Sync>;

/// What a caller asks of a plan. `None` and the defaults leave a choice to
/// the adapter ([`PlanOptions::resolve`]).
#[derive(Clone)]
pub struct PlanOptions {
    /// GPU kernel family; None: by adapter.
    pub kernels: Option<KernelFamily>,
    /// GPU convolution kernel; None: by adapter.
    pub conv: Option<ConvKernel>,
    /// Store linear-layer weights as f16 on the GPU (arithmetic stays f32).
    /// Off by default: unmeasured on hardware, no gain on lavapipe.
    pub f16_weights: bool,
    /// Multiply in f16 in the GPU's linear layers (`SHADER_F16`): operands
    /// rounded to f16, each vec4 dot product summed in f16, accumulated in
    /// f32 (`docs/DECISIONS.md`). Off by default: unmeasured on hardware.
    pub f16_arithmetic: bool,
    /// Write inputs through mappings of their own buffers where the device
    /// has unified memory (one copy instead of two); on by default.
    pub mapped_inputs: bool,
    /// How long one GPU run may take before it is an error.
    pub gpu_timeout: Duration,
    /// Fold each LayerNorm that feeds one linear layer into that layer
    /// (`passes::fold_norms`): two dispatches fewer per encoder block.
    pub fold_norms: bool,
    /// Fuse small encoder blocks into one op (`passes::fuse_blocks`). Off by
    /// default: on lavapipe the fused kernel is slower than the block's
    /// separate kernels (`docs/PERFORMANCE.md`), and no hardware GPU has
    /// measured it yet.
    pub fused_blocks: bool,
    /// Cut a CPU batch into parts, each a whole plan (`cpu::split`).
    pub cpu_split: bool,
    /// Run 3 × 3 stride-1 convolutions on the CPU by Winograd's minimal
    /// filtering where it is faster (`cpu::winograd::choose`: F(4×4, 3×3)
    /// or F(2×2, 3×3) per layer, 4 or 2.25 times fewer multiplies), results
    /// within rounding of the direct sum (`docs/DECISIONS.md`); on by default.
    pub cpu_winograd: bool,
    /// Parts per thread when a CPU batch is cut (at least 1): idle threads
    /// take the parts a busy one has not started, so a core that another
    /// process holds costs about its share. 1 is one fixed part per thread.
    pub cpu_parts_per_thread: usize,
    /// Called with a report of every plan made.
    pub on_plan: Option<PlanHook>,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions {
            kernels: None,
            conv: None,
            f16_weights: false,
            f16_arithmetic: false,
            mapped_inputs: true,
            gpu_timeout: Duration::from_secs(120),
            fold_norms: true,
            fused_blocks: false,
            cpu_split: true,
            cpu_winograd: true,
            cpu_parts_per_thread: 4,
            on_plan: None,
        }
    }
}

impl std::fmt::Debug for PlanOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlanOptions")
            .field("kernels", &self.kernels)
            .field("conv", &self.conv)
            .field("f16_weights", &self.f16_weights)
            .field("f16_arithmetic", &self.f16_arithmetic)
            .field("mapped_inputs", &self.mapped_inputs)
            .field("gpu_timeout", &self.gpu_timeout)
            .field("fold_norms", &self.fold_norms)
            .field("fused_blocks", &self.fused_blocks)
            .field("cpu_split", &self.cpu_split)
            .field("cpu_winograd", &self.cpu_winograd)
            .field("cpu_parts_per_thread", &self.cpu_parts_per_thread)
            .field("on_plan", &self.on_plan.is_some())
            .finish()
    }
}

/// The facts about a device that the choices depend on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdapterFacts {
    /// A software rasteriser (lavapipe, WARP, SwiftShader).
    pub software: bool,
    /// Subgroups are on and always exactly 8 lanes wide.
    pub subgroup8: bool,
    /// Memory the host and device share, with `MAPPABLE_PRIMARY_BUFFERS`.
    pub mappable: bool,
    /// f16 arithmetic in shaders (`SHADER_F16`).
    pub f16: bool,
}

impl AdapterFacts {
    /// The CPU backend: no adapter.
    pub const CPU: AdapterFacts = AdapterFacts {
        software: false,
        subgroup8: false,
        mappable: false,
        f16: false,
    };

    /// Memory the host and device share (lavapipe, integrated GPUs): the
    /// device is opened with `MAPPABLE_PRIMARY_BUFFERS` there.
    pub fn unified(device_type: wgpu::DeviceType) -> bool {
        matches!(
            device_type,
            wgpu::DeviceType::Cpu | wgpu::DeviceType::IntegratedGpu
        )
    }

    /// The facts of an adapter (or a device opened on it) with `features`.
    pub fn of(info: &wgpu::AdapterInfo, features: wgpu::Features) -> Self {
        AdapterFacts {
            software: info.device_type == wgpu::DeviceType::Cpu,
            subgroup8: features.contains(wgpu::Features::SUBGROUP)
                && info.subgroup_min_size == 8
                && info.subgroup_max_size == 8,
            mappable: features.contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS)
                && Self::unified(info.device_type),
            f16: features.contains(wgpu::Features::SHADER_F16),
        }
    }
}

/// The choices a plan is made with, every one decided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolved {
    /// GPU kernel family.
    pub kernels: KernelFamily,
    /// GPU convolution kernel.
    pub conv: ConvKernel,
    /// f16 weight storage.
    pub f16_weights: bool,
    /// f16 arithmetic in linear layers.
    pub f16_arithmetic: bool,
    /// Inputs written through mappings.
    pub mapped_inputs: bool,
    /// GPU run timeout.
    pub gpu_timeout: Duration,
    /// LayerNorms folded into linear layers.
    pub fold_norms: bool,
    /// Small encoder blocks fused.
    pub fused_blocks: bool,
    /// CPU batches cut into parts.
    pub cpu_split: bool,
    /// 3 × 3 convolutions by Winograd on the CPU.
    pub cpu_winograd: bool,
    /// Parts per thread of a cut batch (at least 1).
    pub cpu_parts_per_thread: usize,
}

impl PlanOptions {
    /// The one place defaults are chosen per adapter. Software adapters with
    /// 8-lane subgroups get the subgroup kernels (weights shared by
    /// `subgroupBroadcast`: 3 gathers per 16 dot products instead of 8),
    /// other software adapters the register-blocked ones, hardware GPUs the
    /// workgroup-tiled ones; inputs are mapped only where memory is shared.
    pub fn resolve(&self, facts: &AdapterFacts) -> Resolved {
        let by_adapter = match (facts.software, facts.subgroup8) {
            (true, true) => KernelFamily::Subgroup,
            (true, false) => KernelFamily::Blocked,
            (false, _) => KernelFamily::Tiled,
        };
        let conv = if facts.software && facts.subgroup8 {
            ConvKernel::Subgroup
        } else {
            ConvKernel::Blocked
        };
        Resolved {
            kernels: self.kernels.unwrap_or(by_adapter),
            conv: self.conv.unwrap_or(conv),
            f16_weights: self.f16_weights,
            f16_arithmetic: self.f16_arithmetic,
            mapped_inputs: self.mapped_inputs && facts.mappable,
            gpu_timeout: self.gpu_timeout,
            fold_norms: self.fold_norms,
            fused_blocks: self.fused_blocks,
            cpu_split: self.cpu_split,
            cpu_winograd: self.cpu_winograd,
            cpu_parts_per_thread: self.cpu_parts_per_thread.max(1),
        }
    }
}

impl std::fmt::Display for Resolved {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let on = |b: bool| if b { "on" } else { "off" };
        write!(
            f,
            "kernels {}, conv {}, f16 weights {}, f16 arithmetic {}, mapped inputs {}, GPU timeout {} s, \
             fold norms {}, fused blocks {}, CPU split {} ({} parts per thread), CPU Winograd {}",
            format!("{:?}", self.kernels).to_lowercase(),
            format!("{:?}", self.conv).to_lowercase(),
            on(self.f16_weights),
            on(self.f16_arithmetic),
            on(self.mapped_inputs),
            self.gpu_timeout.as_secs_f64(),
            on(self.fold_norms),
            on(self.fused_blocks),
            on(self.cpu_split),
            self.cpu_parts_per_thread,
            on(self.cpu_winograd),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAVAPIPE: AdapterFacts = AdapterFacts {
        software: true,
        subgroup8: true,
        mappable: true,
        f16: true,
    };
    const DISCRETE: AdapterFacts = AdapterFacts {
        software: false,
        subgroup8: false,
        mappable: false,
        f16: true,
    };

    #[test]
    fn defaults_follow_the_adapter() {
        let r = PlanOptions::default().resolve(&LAVAPIPE);
        assert_eq!(
            (r.kernels, r.conv, r.mapped_inputs),
            (KernelFamily::Subgroup, ConvKernel::Subgroup, true)
        );
        let r = PlanOptions::default().resolve(&DISCRETE);
        assert_eq!(
            (r.kernels, r.conv, r.mapped_inputs),
            (KernelFamily::Tiled, ConvKernel::Blocked, false)
        );
        let soft = AdapterFacts {
            subgroup8: false,
            ..LAVAPIPE
        };
        assert_eq!(
            PlanOptions::default().resolve(&soft).kernels,
            KernelFamily::Blocked
        );
    }

    #[test]
    fn a_request_overrides_the_adapter_but_not_its_abilities() {
        let opts = PlanOptions {
            kernels: Some(KernelFamily::Tiled),
            conv: Some(ConvKernel::Direct),
            mapped_inputs: true,
            ..PlanOptions::default()
        };
        let r = opts.resolve(&DISCRETE);
        assert_eq!(
            (r.kernels, r.conv),
            (KernelFamily::Tiled, ConvKernel::Direct)
        );
        // Mapping needs shared memory: asking for it does not make it so.
        assert!(!r.mapped_inputs);
        let off = PlanOptions {
            mapped_inputs: false,
            ..PlanOptions::default()
        };
        assert!(!off.resolve(&LAVAPIPE).mapped_inputs);
    }
}
