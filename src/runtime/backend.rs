#![warn(missing_docs)]
//! Where a graph runs: a device and the options its plans are made with.
//! A graph is planned once on a backend ([`crate::runtime::plan::Plan`]), then its
//! inputs are written, it is run and its outputs are read, as often as the
//! caller likes.

use std::sync::Arc;

use std::borrow::Cow;

use crate::cpu::{split, CpuPlan};
use crate::error::Result;
use crate::gpu::{AdapterRequest, GpuContext, GpuPlan, WgpuBackend};
use crate::graph::Graph;
use crate::ops::{OpInfo, ValueId};
use crate::reference::ReferencePlan;
use crate::runtime::options::{AdapterFacts, PlanOptions, PlanReport, Resolved};
pub use crate::runtime::plan::{KernelTime, Plan, RunStats};

/// Builds a model's graph for a batch of that many samples.
pub type GraphFor<'a> = &'a dyn Fn(usize) -> Result<Graph>;

/// The names [`Backend::named`] takes.
pub const BACKEND_NAMES: &[&str] = &[
    "auto",
    "gpu",
    "cpu",
    "reference",
    "vulkan",
    "metal",
    "dx12",
    "gl",
];

/// The device a graph runs on.
#[derive(Clone)]
pub enum Device {
    /// The fast CPU backend (`crate::cpu`): SIMD, packed and tiled kernels
    /// on every thread.
    Cpu,
    /// The reference backend (`crate::reference`): plain scalar loops on
    /// one thread, the spec's graph as written, for checking a result.
    Reference,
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

    /// The reference backend with default options: it runs the spec's
    /// graph as built, without the passes the options turn on, so that it
    /// checks them too.
    pub fn reference() -> Self {
        Backend {
            device: Device::Reference,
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
        use crate::gpu::context::{describe, is_software};
        let cpu = |why: String| (Backend::cpu().with_options(options.clone()), Some(why));
        let failed = |e: crate::Error| cpu(format!("{e}\nnotice: running the CPU backend instead"));
        // A software adapter is passed over before a device is opened on it.
        let adapter = match GpuContext::adapter(req) {
            Ok(a) => a,
            Err(e) => return failed(e),
        };
        let info = adapter.get_info();
        if pass_software && is_software(&info) {
            return cpu(format!(
                "the only GPU adapter is {}, a software rasteriser that runs these models \
                 slower than the CPU backend (`vitped bench`); running the CPU backend \
                 (`Backend::gpu` runs the adapter)",
                describe(&info)
            ));
        }
        match GpuContext::open(&adapter) {
            Ok(c) => (Backend::gpu(Arc::new(c)).with_options(options), None),
            Err(e) => failed(e),
        }
    }

    /// The backend a name asks for, mapped here once for the command line,
    /// Python and C: `auto` (a hardware GPU, else the CPU backend with the
    /// notice saying why), `gpu` (any adapter, software ones too), `cpu`,
    /// `vulkan`, `metal`, `dx12` or `gl` (that wgpu backend only); `adapter`
    /// picks the first adapter whose name contains it.
    ///
    /// # Errors
    /// [`crate::Error::Field`] (`backend`) for another name, listing
    /// [`BACKEND_NAMES`]; [`crate::Error::Gpu`] when a GPU was asked for and
    /// none is found.
    pub fn named(
        name: &str,
        adapter: Option<&str>,
        options: PlanOptions,
    ) -> Result<(Self, Option<String>)> {
        let req = |backend| AdapterRequest {
            backend,
            name: adapter.map(String::from),
        };
        let gpu = |backend| -> Result<(Self, Option<String>)> {
            let ctx = GpuContext::new(&req(backend))?;
            Ok((
                Backend::gpu(Arc::new(ctx)).with_options(options.clone()),
                None,
            ))
        };
        match name.to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::auto(&req(None), options)),
            "cpu" => Ok((Backend::cpu().with_options(options), None)),
            "reference" => Ok((Backend::reference().with_options(options), None)),
            "gpu" => gpu(None),
            other => match WgpuBackend::parse(other) {
                Some(b) => gpu(Some(b)),
                None => Err(crate::Error::field(
                    "backend",
                    format!(
                        "{name:?} is not a backend; the backends are {}",
                        BACKEND_NAMES.join(", ")
                    ),
                )),
            },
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
            Device::Reference => "reference".into(),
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
            Device::Cpu | Device::Reference => None,
        }
    }

    /// The choices this backend's plans are made with.
    pub fn resolved(&self) -> Resolved {
        match &self.device {
            Device::Cpu | Device::Reference => self.options.resolve(&AdapterFacts::CPU),
            Device::Gpu(c) => self.options.resolve(&c.facts()),
        }
    }

    /// `graph` as this backend runs it: the spec's graph rewritten by the
    /// passes its options turn on (`passes`), or as built on the reference
    /// backend. Inputs and outputs keep their ids.
    pub fn rewrite<'g>(&self, graph: &'g Graph) -> Cow<'g, Graph> {
        match self.device {
            Device::Reference => Cow::Borrowed(graph),
            _ => crate::passes::apply(graph, &self.resolved()),
        }
    }

    /// Plans `graph` here, whole; `reads` are the values `Plan::read` may return.
    ///
    /// # Errors
    /// [`crate::Error::Plan`] when the plan is over the limits or the device's
    /// (the message names the tensor and the sizes), [`crate::Error::Gpu`] when
    /// a kernel does not compile.
    pub fn plan(&self, graph: &Graph, reads: &[ValueId]) -> Result<Box<dyn Plan>> {
        self.plan_route(graph, None, reads)
    }

    /// Plans `graph`, which `graph_for` built for `batch` samples: the one
    /// place a CPU batch is cut into parts (`cpu::split`, by
    /// `PlanOptions::cpu_split` and the threads), each `graph_for(part)`
    /// planned whole; other backends plan `graph` whole.
    ///
    /// # Errors
    /// As [`Backend::plan`], and `graph_for`'s.
    pub fn plan_batch(
        &self,
        graph: &Graph,
        graph_for: GraphFor<'_>,
        batch: usize,
        reads: &[ValueId],
    ) -> Result<Box<dyn Plan>> {
        self.plan_route(graph, Some((graph_for, batch)), reads)
    }

    /// The one planning route: the passes, then the device's plan.
    fn plan_route(
        &self,
        graph: &Graph,
        cut: Option<(GraphFor<'_>, usize)>,
        reads: &[ValueId],
    ) -> Result<Box<dyn Plan>> {
        let resolved = self.resolved();
        let rewritten = self.rewrite(graph);
        let plan: Box<dyn Plan> = match &self.device {
            Device::Cpu => {
                let part_graph = |f: GraphFor<'_>, b| -> Result<Graph> {
                    Ok(crate::passes::apply(&f(b)?, &resolved).into_owned())
                };
                let split = match cut {
                    Some((f, batch)) => {
                        split::cut(graph, batch, reads, &resolved, |b| part_graph(f, b))?
                    }
                    None => None,
                };
                match split {
                    Some(p) => Box::new(p),
                    None => Box::new(CpuPlan::new(&rewritten, reads, &resolved)?),
                }
            }
            Device::Reference => Box::new(ReferencePlan::new(graph, reads)?),
            Device::Gpu(ctx) => Box::new(GpuPlan::new(ctx, &rewritten, reads, &resolved)?),
        };
        self.report(&rewritten, plan.kernels());
        Ok(plan)
    }

    /// Hands a plan's report to [`PlanOptions::on_plan`], where set.
    fn report(&self, graph: &Graph, kernels: Vec<Vec<&'static str>>) {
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
