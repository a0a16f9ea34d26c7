//! Kernel by kernel timing of a plan (`vitped profile`): each dispatch in
//! its own compute pass with a timestamp at either end. Diagnostics, not
//! inference: the query set and its buffers are made per call, and plain
//! runs keep their single pass.

use super::plan::{map_and_wait, GpuPlan};
use crate::error::{Error, Result};
use crate::runtime::plan::KernelTime;

/// Dispatches per submission: two queries each, under wgpu's 4,096 per set.
const CHUNK: usize = 1024;

impl GpuPlan {
    /// Runs every dispatch once on the inputs last written, timing each.
    pub(super) fn time_dispatches(&mut self) -> Result<Vec<KernelTime>> {
        self.check_runnable()?;
        let ctx = self.ctx.clone();
        let device = &ctx.device;
        if !device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            return Err(Error::Plan(format!(
                "{} has no timestamp queries: its kernels cannot be timed one by one",
                ctx.describe()
            )));
        }
        ctx.take_error()?;
        let most = self.dispatches.len().clamp(1, CHUNK);
        let set = device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("profile"),
            ty: wgpu::QueryType::Timestamp,
            count: (2 * most) as u32,
        });
        let bytes = (16 * most) as u64;
        let resolve = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profile resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profile readback"),
            size: bytes,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let period = ctx.queue.get_timestamp_period() as f64 * 1e-9;
        let mut times = Vec::with_capacity(self.dispatches.len());
        for chunk in self.dispatches.chunks(CHUNK) {
            let queries = 2 * chunk.len() as u32;
            let index = ctx
                .queue
                .submit([encode_timed(device, chunk, &set, &resolve, &staging)]);
            let slice = staging.slice(..8 * queries as u64);
            let what = "profile readback";
            map_and_wait(
                &ctx,
                self.timeout,
                &mut self.broken,
                slice,
                wgpu::MapMode::Read,
                Some(index),
                what,
            )?;
            {
                let view = slice
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(format!("profile readback failed: {e}")))?;
                let stamps: &[u64] = bytemuck::cast_slice(&view);
                for (d, pair) in chunk.iter().zip(stamps.chunks_exact(2)) {
                    times.push(KernelTime {
                        op: d.op,
                        kernel: d.kernel,
                        seconds: pair[1].saturating_sub(pair[0]) as f64 * period,
                    });
                }
            }
            staging.unmap();
        }
        Ok(times)
    }
}

/// Each dispatch of `chunk` in a compute pass of its own between two
/// timestamps, then the timestamps resolved and copied into `staging`.
fn encode_timed(
    device: &wgpu::Device,
    chunk: &[super::plan::Dispatch],
    set: &wgpu::QuerySet,
    resolve: &wgpu::Buffer,
    staging: &wgpu::Buffer,
) -> wgpu::CommandBuffer {
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("profile"),
    });
    for (j, d) in chunk.iter().enumerate() {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(d.kernel),
            timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                query_set: set,
                beginning_of_pass_write_index: Some(2 * j as u32),
                end_of_pass_write_index: Some(2 * j as u32 + 1),
            }),
        });
        pass.set_pipeline(&d.pipeline.pipeline);
        pass.set_bind_group(0, &d.bind_group, &[]);
        pass.dispatch_workgroups(d.groups[0], d.groups[1], d.groups[2]);
    }
    let queries = 2 * chunk.len() as u32;
    enc.resolve_query_set(set, 0..queries, resolve, 0);
    enc.copy_buffer_to_buffer(resolve, 0, staging, 0, Some(8 * queries as u64));
    enc.finish()
}
