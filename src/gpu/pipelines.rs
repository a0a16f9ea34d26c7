//! Compiled pipelines, cached by kernel name and override constants.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::kernel::{Declared, KernelSource};
use crate::error::{Error, Result};

/// A compiled kernel and its bind group layout.
pub struct Pipeline {
    /// The pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// Its bind group layout (group 0).
    pub layout: wgpu::BindGroupLayout,
}

/// Pipelines compiled on first use and kept.
#[derive(Default)]
pub struct PipelineCache {
    pipelines: Mutex<HashMap<String, Arc<Pipeline>>>,
}

impl PipelineCache {
    /// The pipeline of `kernel` with `constants`, compiled if new.
    pub fn get(
        &self,
        device: &wgpu::Device,
        kernel: &KernelSource,
        constants: &[(&str, f64)],
    ) -> Result<Arc<Pipeline>> {
        let key = format!("{}{constants:?}", kernel.name);
        if let Some(p) = self.pipelines.lock().unwrap().get(&key) {
            return Ok(p.clone());
        }
        let name = kernel.name;
        let declared = kernel.declared()?;
        let wgsl = kernel.wgsl();
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(name),
            source: wgpu::ShaderSource::Wgsl(wgsl.into()),
        });
        // The layout the kernel declares, read-only where it only reads: the
        // device checks the shader against it, and bind groups against both.
        let layout = explicit_layout(device, name, declared);
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(name),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(name),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(kernel.entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants,
                ..Default::default()
            },
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("kernel `{name}` does not compile: {e}")));
        }
        let p = Arc::new(Pipeline { pipeline, layout });
        self.pipelines.lock().unwrap().insert(key, p.clone());
        Ok(p)
    }
}

/// The bind group layout of `declared`: the uniform parameter block and
/// each storage buffer, read-only where the kernel declares `read`.
fn explicit_layout(
    device: &wgpu::Device,
    name: &str,
    declared: &[Declared],
) -> wgpu::BindGroupLayout {
    let entries: Vec<wgpu::BindGroupLayoutEntry> = declared
        .iter()
        .map(|d| wgpu::BindGroupLayoutEntry {
            binding: d.binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: if d.uniform {
                    wgpu::BufferBindingType::Uniform
                } else {
                    wgpu::BufferBindingType::Storage {
                        read_only: d.read_only,
                    }
                },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(name),
        entries: &entries,
    })
}
