//! Choosing an adapter and opening a device on it.

use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// The hint printed whenever no GPU adapter can be found.
pub const INSTALL_HINT: &str = "no GPU adapter found. Install a Vulkan driver (on Debian/Ubuntu: \
`apt-get install mesa-vulkan-drivers libvulkan1` gives the lavapipe software adapter), \
or run with `--backend cpu`, which needs no GPU";

/// How the user asked for an adapter: `--backend` / `VITPED_BACKEND` and
/// `--adapter` / `WGPU_ADAPTER_NAME`.
#[derive(Clone, Debug, Default)]
pub struct AdapterRequest {
    pub backend: Option<String>,
    pub name: Option<String>,
}

impl AdapterRequest {
    /// Fills unset fields from the environment.
    pub fn with_env(mut self) -> Self {
        if self.backend.is_none() {
            self.backend = std::env::var("VITPED_BACKEND")
                .ok()
                .filter(|s| !s.is_empty());
        }
        if self.name.is_none() {
            self.name = std::env::var("WGPU_ADAPTER_NAME")
                .ok()
                .filter(|s| !s.is_empty());
        }
        self
    }

    fn backends(&self) -> Result<wgpu::Backends> {
        Ok(match self.backend.as_deref().map(str::to_ascii_lowercase).as_deref() {
            None | Some("gpu") | Some("auto") => wgpu::Backends::all(),
            Some("vulkan") => wgpu::Backends::VULKAN,
            Some("metal") => wgpu::Backends::METAL,
            Some("dx12") => wgpu::Backends::DX12,
            Some("gl") => wgpu::Backends::GL,
            Some(other) => {
                return Err(Error::Gpu(format!(
                    "unknown backend `{other}`: expected vulkan, metal, dx12 or gl (or cpu for the CPU backend)"
                )))
            }
        })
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
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    pub kernels: super::kernels::KernelCache,
    /// Validation errors that escaped an error scope, reported by the next call.
    pub(crate) lost: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    pub fn new(req: &AdapterRequest) -> Result<Self> {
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
        let adapter = &adapters[i];
        let info = adapter.get_info();
        let limits = adapter.limits();
        let desc = wgpu::DeviceDescriptor {
            label: Some("vitped"),
            required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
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
            let mut slot = sink.lock().unwrap();
            if slot.is_none() {
                *slot = Some(e.to_string());
            }
        }));
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            kernels: Default::default(),
            lost,
        })
    }

    /// True on software rasterisers (lavapipe, WARP, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    pub(crate) fn take_error(&self) -> Result<()> {
        match self.lost.lock().unwrap().take() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }
}
