//! The WGSL kernels, one file per op family under `shaders/`, compiled into
//! pipelines on first use and cached by name.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

const ACTIVATION: &str = include_str!("../../shaders/activation.wgsl");

/// Kernel source and entry point by name; kernels that call GELU or sigmoid
/// get the shared activation functions prepended. Variants of one op share a
/// file and differ in entry point.
fn source(name: &str) -> Option<(String, &'static str)> {
    let layernorm = include_str!("../../shaders/layernorm.wgsl");
    let entry = match name {
        "layernorm" => "per_row",
        "layernorm_wg" => "per_workgroup",
        _ => "main",
    };
    let (body, needs_activation) = match name {
        "linear_blocked" => (include_str!("../../shaders/linear_blocked.wgsl"), true),
        "linear_tiled" => (include_str!("../../shaders/linear_tiled.wgsl"), true),
        "linear_small" => (include_str!("../../shaders/linear_small.wgsl"), true),
        "attention" => (include_str!("../../shaders/attention.wgsl"), false),
        "attention_scalar" => (include_str!("../../shaders/attention_scalar.wgsl"), false),
        "layernorm" | "layernorm_wg" => (layernorm, false),
        "elementwise" => (include_str!("../../shaders/elementwise.wgsl"), true),
        "positions" => (include_str!("../../shaders/positions.wgsl"), false),
        "patchify" => (include_str!("../../shaders/patchify.wgsl"), false),
        "feature_tokens" => (include_str!("../../shaders/feature_tokens.wgsl"), false),
        "mean_pool" => (include_str!("../../shaders/mean_pool.wgsl"), false),
        "copy" => (include_str!("../../shaders/copy.wgsl"), false),
        "lstm" => (include_str!("../../shaders/lstm.wgsl"), true),
        _ => return None,
    };
    let src = if needs_activation {
        format!("{ACTIVATION}\n{body}")
    } else {
        body.to_string()
    };
    Some((src, entry))
}

/// Every kernel name, for tests that compile them all.
pub const KERNELS: &[&str] = &[
    "linear_blocked",
    "linear_tiled",
    "linear_small",
    "attention",
    "attention_scalar",
    "layernorm",
    "layernorm_wg",
    "elementwise",
    "positions",
    "patchify",
    "feature_tokens",
    "mean_pool",
    "copy",
    "lstm",
];

/// How the linear layer (and with it the row reductions) is computed.
/// Software adapters run the register-blocked kernel and one-invocation-per-row
/// LayerNorm best (workgroup barriers are costly there); hardware GPUs favour
/// the workgroup-memory tiled linear and the workgroup-per-row LayerNorm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinearVariant {
    Blocked,
    Tiled,
}

impl LinearVariant {
    pub fn for_adapter(device_type: wgpu::DeviceType) -> Self {
        match device_type {
            wgpu::DeviceType::Cpu => LinearVariant::Blocked,
            _ => LinearVariant::Tiled,
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "blocked" => Some(LinearVariant::Blocked),
            "tiled" => Some(LinearVariant::Tiled),
            _ => None,
        }
    }
}

pub struct Kernel {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

#[derive(Default)]
pub struct KernelCache {
    kernels: Mutex<HashMap<String, Arc<Kernel>>>,
}

impl KernelCache {
    pub fn get(&self, device: &wgpu::Device, name: &str) -> Result<Arc<Kernel>> {
        if let Some(k) = self.kernels.lock().unwrap().get(name) {
            return Ok(k.clone());
        }
        let (src, entry) =
            source(name).ok_or_else(|| Error::Gpu(format!("no kernel named `{name}`")))?;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(name),
            source: wgpu::ShaderSource::Wgsl(src.into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(name),
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("kernel `{name}` does not compile: {e}")));
        }
        let layout = pipeline.get_bind_group_layout(0);
        let k = Arc::new(Kernel { pipeline, layout });
        self.kernels
            .lock()
            .unwrap()
            .insert(name.to_string(), k.clone());
        Ok(k)
    }
}
