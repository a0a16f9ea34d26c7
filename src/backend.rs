#![warn(missing_docs)]
//! Where a graph runs: a device and the options its plans are made with.
//! A graph is planned once on a backend ([`crate::plan::Plan`]), then its
//! inputs are written, it is run and its outputs are read, as often as the
//! caller likes.

use std::sync::Arc;

use std::borrow::Cow;

use crate::cpu::CpuPlan;
use crate::error::Result;
use crate::gpu::{AdapterRequest, GpuContext, GpuPlan};
use crate::graph::Graph;
use crate::ops::{OpInfo, ValueId};
use crate::options::{AdapterFacts, PlanOptions, PlanReport, Resolved};
pub use crate::plan::{KernelTime, Plan, RunStats};

/// The device a graph runs on.
#[derive(Clone)]
pub enum Device {
    /// The CPU reference backend.
    Cpu,
    /// A wgpu adapter.
    Gpu(Arc<GpuContext>),
}

/// Where a graph runs, and how ([`PlanOptions`]): every plan made through a
/// backend gets its options, so one value decides for a whole command.
#[derive(Clone)]
pub struct Backend {
    /// The device.
    pub device: Device,
    /// How its plans are made.
    pub options: PlanOptions,
}

impl Backend {
    /// The CPU backend with default options.
    pub fn cpu() -> Self {
        Backend {
            device: Device::Cpu,
            options: PlanOptions::default(),
        }
    }

    /// A GPU backend with default options.
    pub fn gpu(ctx: Arc<GpuContext>) -> Self {
        Backend {
            device: Device::Gpu(ctx),
            options: PlanOptions::default(),
        }
    }

    /// A hardware GPU if `req` finds one, else the CPU backend, both with
    /// `options`: what `--backend auto` runs, and the bindings' `auto`. A
    /// software adapter (lavapipe) is passed over because it runs these
    /// models slower than the CPU backend. The second value says why the
    /// CPU was chosen, where it was.
    pub fn auto(req: &AdapterRequest, options: PlanOptions) -> (Self, Option<String>) {
        Self::gpu_or_cpu(req, options, true)
    }

    /// The adapter `req` finds (a software one too, unless `pass_software`),
    /// else the CPU backend with a notice saying why.
    pub fn gpu_or_cpu(
        req: &AdapterRequest,
        options: PlanOptions,
        pass_software: bool,
    ) -> (Self, Option<String>) {
        match GpuContext::new(req) {
            Ok(c) if pass_software && c.is_software() => {
                let why = format!(
                    "the only GPU adapter is {}, a software rasteriser that runs these models \
                     slower than the CPU backend (`vitped bench`); running the CPU backend \
                     (`--backend gpu` runs the adapter)",
                    c.describe()
                );
                (Backend::cpu().with_options(options), Some(why))
            }
            Ok(c) => (Backend::gpu(Arc::new(c)).with_options(options), None),
            Err(e) => {
                let why = format!("{e}\nnotice: running the CPU backend instead");
                (Backend::cpu().with_options(options), Some(why))
            }
        }
    }

    /// The same device with `options`.
    pub fn with_options(mut self, options: PlanOptions) -> Self {
        self.options = options;
        self
    }

    /// `cpu`, or `gpu: ` and the adapter.
    pub fn name(&self) -> String {
        match &self.device {
            Device::Cpu => "cpu".into(),
            Device::Gpu(c) => format!("gpu: {}", c.describe()),
        }
    }

    /// True for a wgpu adapter.
    pub fn is_gpu(&self) -> bool {
        matches!(self.device, Device::Gpu(_))
    }

    /// The GPU context, on a GPU backend.
    pub fn gpu_context(&self) -> Option<&Arc<GpuContext>> {
        match &self.device {
            Device::Gpu(c) => Some(c),
            Device::Cpu => None,
        }
    }

    /// The choices this backend's plans are made with.
    pub fn resolved(&self) -> Resolved {
        match &self.device {
            Device::Cpu => self.options.resolve(&AdapterFacts::CPU),
            Device::Gpu(c) => self.options.resolve(&c.facts()),
        }
    }

    /// `graph` as this backend runs it: the spec's graph rewritten by the
    /// passes its options turn on (`passes`). Inputs and outputs keep their ids.
    pub fn rewrite<'g>(&self, graph: &'g Graph) -> Cow<'g, Graph> {
        crate::passes::apply(graph, &self.resolved())
    }

    /// Plans `graph` here; `reads` are the values `Plan::read` may return.
    ///
    /// # Errors
    /// [`crate::Error::Plan`] when the plan is over the limits or the device's
    /// (the message names the tensor and the sizes), [`crate::Error::Gpu`] when
    /// a kernel does not compile.
    pub fn plan(&self, graph: &Graph, reads: &[ValueId]) -> Result<Box<dyn Plan>> {
        let resolved = self.resolved();
        let graph = crate::passes::apply(graph, &resolved);
        let plan: Box<dyn Plan> = match &self.device {
            Device::Cpu => Box::new(CpuPlan::new(&graph, reads, &resolved)?),
            Device::Gpu(ctx) => Box::new(GpuPlan::new(ctx, &graph, reads, &resolved)?),
        };
        self.report(&graph, plan.kernels());
        Ok(plan)
    }

    /// Hands a plan's report to [`PlanOptions::on_plan`], where set.
    pub(crate) fn report(&self, graph: &Graph, kernels: Vec<Vec<&'static str>>) {
        let Some(hook) = &self.options.on_plan else {
            return;
        };
        let ops = graph
            .ops
            .iter()
            .zip(kernels)
            .map(|(op, k)| (op.name().to_string(), k))
            .collect();
        hook(&PlanReport {
            backend: self.name(),
            options: self.resolved(),
            ops,
        });
    }
}

/// The largest |a - b| over two equally long outputs (GPU against CPU).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}
