//! Choosing an adapter and opening a device on it.

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::runtime::options::AdapterFacts;

/// The hint printed whenever no GPU adapter can be found.
pub const INSTALL_HINT: &str = "no GPU adapter found. Install a Vulkan driver (on Debian/Ubuntu: \
`apt-get install mesa-vulkan-drivers libvulkan1` gives the lavapipe software adapter), \
or run on the CPU backend (`Backend::cpu`), which needs no GPU";

/// A wgpu backend a user may name (`--backend vulkan`, ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WgpuBackend {
    /// Vulkan (Linux, Windows, Android).
    Vulkan,
    /// Metal (macOS, iOS).
    Metal,
    /// DirectX 12 (Windows).
    Dx12,
    /// OpenGL / GLES.
    Gl,
}

impl WgpuBackend {
    fn bits(self) -> wgpu::Backends {
        match self {
            WgpuBackend::Vulkan => wgpu::Backends::VULKAN,
            WgpuBackend::Metal => wgpu::Backends::METAL,
            WgpuBackend::Dx12 => wgpu::Backends::DX12,
            WgpuBackend::Gl => wgpu::Backends::GL,
        }
    }

    /// `vulkan`, `metal`, `dx12` or `gl`.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s.to_ascii_lowercase().as_str() {
            "vulkan" => WgpuBackend::Vulkan,
            "metal" => WgpuBackend::Metal,
            "dx12" => WgpuBackend::Dx12,
            "gl" => WgpuBackend::Gl,
            _ => return None,
        })
    }

    /// Whether wgpu was built with this backend for this platform.
    fn compiled_in(self) -> bool {
        match self {
            WgpuBackend::Vulkan | WgpuBackend::Gl => cfg!(any(
                target_os = "linux",
                target_os = "windows",
                target_os = "android",
                target_os = "freebsd"
            )),
            WgpuBackend::Metal => cfg!(any(target_os = "macos", target_os = "ios")),
            WgpuBackend::Dx12 => cfg!(target_os = "windows"),
        }
    }
}

/// How the user asked for an adapter: `--backend` / `VITPED_BACKEND` and
/// `--adapter` / `WGPU_ADAPTER_NAME`.
#[derive(Clone, Debug, Default)]
pub struct AdapterRequest {
    /// One wgpu backend only; None tries them all.
    pub backend: Option<WgpuBackend>,
    /// Pick the first adapter whose name contains this (case-insensitive).
    pub name: Option<String>,
}

impl AdapterRequest {
    fn backends(&self) -> Result<wgpu::Backends> {
        match self.backend {
            None => Ok(wgpu::Backends::all()),
            Some(b) if !b.compiled_in() => Err(Error::Gpu(format!(
                "the {b:?} backend does not exist on this platform ({}); use vulkan or gl here, or the CPU backend (`Backend::cpu`)",
                std::env::consts::OS
            ))),
            Some(b) => Ok(b.bits()),
        }
    }
}

/// Preference order: discrete, integrated, virtual, software, other.
fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

/// An instance of just `backends` (and of those `WGPU_BACKEND` allows):
/// opening GL when it is not wanted costs time and prints EGL noise.
fn new_instance(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    desc.backends &= backends;
    wgpu::Instance::new(desc)
}

/// Every adapter visible to wgpu for the request's backends, best first.
pub fn list_adapters(req: &AdapterRequest) -> Result<Vec<wgpu::Adapter>> {
    let backends = req.backends()?;
    let instance = new_instance(backends);
    let mut adapters = pollster::block_on(instance.enumerate_adapters(backends));
    adapters.sort_by_key(|a| rank(a.get_info().device_type));
    Ok(adapters)
}

/// The adapter the request selects, if any.
pub fn choose(adapters: &[wgpu::Adapter], req: &AdapterRequest) -> Option<usize> {
    let wanted = req.name.as_ref().map(|n| n.to_lowercase());
    adapters.iter().position(|a| match &wanted {
        Some(n) => a.get_info().name.to_lowercase().contains(n),
        None => true,
    })
}

/// An open device and what we know about it.
pub struct GpuContext {
    /// The open device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter it was opened on.
    pub info: wgpu::AdapterInfo,
    /// The adapter's limits (all requested).
    pub limits: wgpu::Limits,
    /// Compiled pipelines, by kernel and constants.
    pub pipelines: super::pipelines::PipelineCache,
    /// Validation errors that escaped an error scope, and device loss,
    /// reported by the next call.
    pub(crate) lost: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    /// Opens the best adapter the request allows (discrete, integrated, virtual, software).
    pub fn new(req: &AdapterRequest) -> Result<Self> {
        Self::open(&Self::adapter(req)?)
    }

    /// The adapter [`GpuContext::new`] would open, not opened: what it is
    /// can be asked first (`Backend::auto` passes over a software one
    /// without opening it, and lavapipe's device costs memory).
    pub fn adapter(req: &AdapterRequest) -> Result<wgpu::Adapter> {
        // Without a named backend, GL is only a fallback: it duplicates the
        // Vulkan adapters where both exist and is the slowest path.
        let mut adapters = if req.backend.is_none() {
            let instance = new_instance(wgpu::Backends::PRIMARY);
            pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY))
        } else {
            Vec::new()
        };
        if adapters.is_empty() {
            adapters = list_adapters(req)?;
        }
        adapters.sort_by_key(|a| rank(a.get_info().device_type));
        if adapters.is_empty() {
            return Err(Error::Gpu(INSTALL_HINT.to_string()));
        }
        let Some(i) = choose(&adapters, req) else {
            let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
            return Err(Error::Gpu(format!(
                "no adapter name contains `{}`; found: {}",
                req.name.clone().unwrap_or_default(),
                names.join(", ")
            )));
        };
        Ok(adapters.swap_remove(i))
    }

    /// Opens a device on `adapter`.
    pub fn open(adapter: &wgpu::Adapter) -> Result<Self> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        // Where GPU memory is host memory (lavapipe, integrated GPUs), input
        // buffers are written in place through a mapping (gpu::plan).
        let unified = AdapterFacts::unified(info.device_type);
        let mut wanted =
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP | wgpu::Features::SHADER_F16;
        if unified {
            wanted |= wgpu::Features::MAPPABLE_PRIMARY_BUFFERS;
        }
        let desc = wgpu::DeviceDescriptor {
            label: Some("vitped"),
            required_features: adapter.features() & wanted,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Gpu(format!("cannot open a device on {}: {e}", info.name)))?;
        let lost = Arc::new(Mutex::new(None));
        let sink = lost.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink.lock().unwrap_or_else(|p| p.into_inner());
            if slot.is_none() {
                *slot = Some(e.to_string());
            }
        }));
        let sink = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            let mut slot = sink.lock().unwrap_or_else(|p| p.into_inner());
            *slot = Some(format!("the device was lost ({reason:?}): {msg}"));
        });
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            pipelines: Default::default(),
            lost,
        })
    }

    /// What the plan options are resolved against (`options`).
    pub fn facts(&self) -> AdapterFacts {
        AdapterFacts::of(&self.info, self.device.features())
    }

    /// True on software rasterisers (lavapipe, WARP, SwiftShader).
    pub fn is_software(&self) -> bool {
        is_software(&self.info)
    }

    pub(crate) fn take_error(&self) -> Result<()> {
        match self.lost.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    /// Name, backend and type of the adapter.
    pub fn describe(&self) -> String {
        describe(&self.info)
    }
}

/// True for software rasterisers (lavapipe, WARP, SwiftShader).
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

/// An adapter's name, backend and kind, for messages.
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

/// What `vitped info` shows of one adapter.
#[derive(Clone, Debug)]
pub struct AdapterInfo {
    /// Adapter name.
    pub name: String,
    /// wgpu backend.
    pub backend: String,
    /// Discrete, integrated, virtual or CPU.
    pub device_type: String,
    /// Driver name and version.
    pub driver: String,
    /// Largest storage binding, bytes.
    pub max_storage_binding: u64,
    /// Largest buffer, bytes.
    pub max_buffer: u64,
    /// Workgroup memory, bytes.
    pub workgroup_memory: u32,
    /// Invocations per workgroup.
    pub invocations_per_workgroup: u32,
    /// Workgroups per dispatch dimension.
    pub workgroups_per_dimension: u32,
    /// SHADER_F16.
    pub f16: bool,
    /// SUBGROUP.
    pub subgroups: bool,
    /// TIMESTAMP_QUERY.
    pub timestamps: bool,
    /// What plan options are resolved against here (`PlanOptions::resolve`).
    pub facts: AdapterFacts,
}

/// Every adapter the request can see, best first, and the index of the one
/// it would choose.
pub fn describe_adapters(req: &AdapterRequest) -> Result<(Vec<AdapterInfo>, Option<usize>)> {
    let adapters = list_adapters(req)?;
    let chosen = choose(&adapters, req);
    let infos = adapters
        .iter()
        .map(|a| {
            let i = a.get_info();
            let l = a.limits();
            let f = a.features();
            AdapterInfo {
                name: i.name.clone(),
                backend: format!("{:?}", i.backend),
                device_type: format!("{:?}", i.device_type),
                driver: format!("{} {}", i.driver, i.driver_info),
                max_storage_binding: l.max_storage_buffer_binding_size,
                max_buffer: l.max_buffer_size,
                workgroup_memory: l.max_compute_workgroup_storage_size,
                invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
                workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
                f16: f.contains(wgpu::Features::SHADER_F16),
                subgroups: f.contains(wgpu::Features::SUBGROUP),
                timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
                facts: AdapterFacts::of(&i, f),
            }
        })
        .collect();
    Ok((infos, chosen))
}
