//! A graph made executable on a device: every buffer, uniform, bind group and
//! pipeline is created here, once. A run writes the inputs, encodes one
//! compute pass, submits once and reads the requested values back.

use std::sync::Arc;

use wgpu::util::DeviceExt;

use super::context::GpuContext;
use super::kernels::{Kernel, LinearVariant};
use crate::error::{Error, Result};
use crate::graph::{Graph, ValueKind};
use crate::ops::{Op, ValueId};

struct Dispatch {
    kernel: Arc<Kernel>,
    bind_group: wgpu::BindGroup,
    groups: [u32; 3],
}

pub struct GpuPlan {
    ctx: Arc<GpuContext>,
    /// The buffer holding each value (slots are shared between dead values).
    buffer_of: Vec<Option<Arc<wgpu::Buffer>>>,
    inputs: Vec<(ValueId, usize)>,
    dispatches: Vec<Dispatch>,
    reads: Vec<(ValueId, usize, usize)>,
    staging: wgpu::Buffer,
    timestamps: Option<(wgpu::QuerySet, wgpu::Buffer, u64)>,
    pub linear_variant: LinearVariant,
}

/// What one run gives back.
pub struct GpuRun {
    /// The requested values, in the order they were asked for.
    pub values: Vec<Vec<f32>>,
    /// Time the compute pass took on the device, where timestamps are supported.
    pub kernel_seconds: Option<f64>,
}

/// Storage buffers are at least 16 bytes and a multiple of 16, so that any
/// kernel may view them as `array<vec4<f32>>`.
fn padded_bytes(len: usize) -> u64 {
    ((len * 4).max(16).div_ceil(16) * 16) as u64
}

/// A 1-D grid of 64-wide workgroups covering `len` items, folded into two
/// dimensions past the per-dimension limit (kernels use `num_workgroups`).
fn grid_1d(len: usize, max_dim: u32) -> [u32; 3] {
    let wgs = len.div_ceil(64).max(1) as u64;
    let x = wgs.min(max_dim as u64);
    [x as u32, wgs.div_ceil(x) as u32, 1]
}

impl GpuPlan {
    pub fn new(
        ctx: &Arc<GpuContext>,
        graph: &Graph,
        reads: &[ValueId],
        variant: Option<LinearVariant>,
    ) -> Result<Self> {
        let device = &ctx.device;
        let max_binding = ctx.limits.max_storage_buffer_binding_size;
        for v in &graph.values {
            let bytes = (v.len() * 4) as u64;
            if bytes > max_binding {
                return Err(Error::Plan(format!(
                    "tensor `{}` {} needs {} MiB, more than this adapter's largest storage binding ({} MiB); \
                     use a smaller batch",
                    v.name,
                    crate::tensor::shape_str(&v.shape),
                    bytes >> 20,
                    max_binding >> 20
                )));
            }
        }
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let alloc = graph.allocate(reads);
        let storage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let slots: Vec<Arc<wgpu::Buffer>> = alloc
            .slot_len
            .iter()
            .enumerate()
            .map(|(i, &len)| {
                Arc::new(device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("slot {i}")),
                    size: padded_bytes(len),
                    usage: storage,
                    mapped_at_creation: false,
                }))
            })
            .collect();
        let mut buffer_of = vec![None; graph.values.len()];
        let mut inputs = Vec::new();
        for (id, v) in graph.values.iter().enumerate() {
            buffer_of[id] = match &v.kind {
                ValueKind::Temp => alloc.slot_of[id].map(|s| slots[s].clone()),
                ValueKind::Input => {
                    inputs.push((id, v.len()));
                    Some(Arc::new(device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(&v.name),
                        size: padded_bytes(v.len()),
                        usage: storage,
                        mapped_at_creation: false,
                    })))
                }
                ValueKind::Const(data) => {
                    let mut bytes = bytemuck::cast_slice::<f32, u8>(data).to_vec();
                    bytes.resize(padded_bytes(data.len()) as usize, 0);
                    Some(Arc::new(device.create_buffer_init(
                        &wgpu::util::BufferInitDescriptor {
                            label: Some(&v.name),
                            contents: &bytes,
                            usage: storage,
                        },
                    )))
                }
            };
        }
        let zeros = Arc::new(device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("no bias"),
            size: 16,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        }));
        let variant = variant.unwrap_or_else(|| LinearVariant::for_adapter(ctx.info.device_type));
        let builder = DispatchBuilder {
            ctx,
            buffer_of: &buffer_of,
            zeros,
        };
        let mut dispatches = Vec::new();
        for op in &graph.ops {
            dispatches.extend(builder.op(op, variant)?);
        }

        let mut offset = 0usize;
        let reads: Vec<(ValueId, usize, usize)> = reads
            .iter()
            .map(|&id| {
                let len = graph.values[id].len();
                let at = offset;
                offset += len;
                (id, at, len)
            })
            .collect();
        let timestamps = ctx
            .device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
            .then(|| {
                let set = device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("pass time"),
                    ty: wgpu::QueryType::Timestamp,
                    count: 2,
                });
                let resolve = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("timestamps"),
                    size: 16,
                    usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                });
                // Timestamps land after the values, 8-byte aligned.
                let at = (offset * 4).div_ceil(8) as u64 * 8;
                (set, resolve, at)
            });
        let staging_bytes = match &timestamps {
            Some((_, _, at)) => at + 16,
            None => (offset * 4).max(4) as u64,
        };
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: staging_bytes.div_ceil(4) * 4,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("planning failed: {e}")));
        }
        Ok(GpuPlan {
            ctx: ctx.clone(),
            buffer_of,
            inputs,
            dispatches,
            reads,
            staging,
            timestamps,
            linear_variant: variant,
        })
    }

    /// Queues an input's data for the next run; the caller has checked its length.
    pub fn write_input(&self, id: ValueId, data: &[f32]) {
        debug_assert!(self
            .inputs
            .iter()
            .any(|&(i, len)| i == id && len == data.len()));
        let buf = self.buffer_of[id].as_ref().expect("input buffer");
        self.ctx
            .queue
            .write_buffer(buf, 0, bytemuck::cast_slice(data));
    }

    /// One submission: every dispatch in one compute pass, then the readback copies.
    pub fn run(&self) -> Result<GpuRun> {
        let ctx = &self.ctx;
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("inference"),
            });
        {
            let timestamp_writes =
                self.timestamps
                    .as_ref()
                    .map(|(set, _, _)| wgpu::ComputePassTimestampWrites {
                        query_set: set,
                        beginning_of_pass_write_index: Some(0),
                        end_of_pass_write_index: Some(1),
                    });
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("graph"),
                timestamp_writes,
            });
            for d in &self.dispatches {
                pass.set_pipeline(&d.kernel.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
                pass.dispatch_workgroups(d.groups[0], d.groups[1], d.groups[2]);
            }
        }
        for &(id, at, len) in &self.reads {
            let buf = self.buffer_of[id]
                .as_ref()
                .expect("read of an unallocated value");
            enc.copy_buffer_to_buffer(
                buf,
                0,
                &self.staging,
                (at * 4) as u64,
                Some((len * 4) as u64),
            );
        }
        if let Some((set, resolve, at)) = &self.timestamps {
            enc.resolve_query_set(set, 0..2, resolve, 0);
            enc.copy_buffer_to_buffer(resolve, 0, &self.staging, *at, Some(16));
        }
        let index = ctx.queue.submit([enc.finish()]);
        let slice = self.staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        ctx.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map_err(|e| Error::Gpu(format!("waiting for the device: {e}")))?;
        ctx.take_error()?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback was dropped".into()))?
            .map_err(|e| Error::Gpu(format!("readback failed: {e}")))?;
        let (values, kernel_seconds) = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("readback failed: {e}")))?;
            let values = self
                .reads
                .iter()
                .map(|&(_, at, len)| {
                    bytemuck::cast_slice::<u8, f32>(&view[at * 4..(at + len) * 4]).to_vec()
                })
                .collect();
            let seconds = self.timestamps.as_ref().map(|(_, _, at)| {
                let at = *at as usize;
                let t: [u64; 2] = [
                    u64::from_le_bytes(view[at..at + 8].try_into().unwrap()),
                    u64::from_le_bytes(view[at + 8..at + 16].try_into().unwrap()),
                ];
                t[1].saturating_sub(t[0]) as f64 * ctx.queue.get_timestamp_period() as f64 * 1e-9
            });
            (values, seconds)
        };
        self.staging.unmap();
        Ok(GpuRun {
            values,
            kernel_seconds,
        })
    }
}

/// Turns ops into dispatches: picks the kernel, writes its uniform, binds its buffers.
struct DispatchBuilder<'a> {
    ctx: &'a GpuContext,
    buffer_of: &'a [Option<Arc<wgpu::Buffer>>],
    zeros: Arc<wgpu::Buffer>,
}

/// A uniform's words: u32 fields, f32 fields as their bits.
fn word(x: usize) -> u32 {
    x as u32
}

/// The `mode` of shaders/elementwise.wgsl.
#[derive(Clone, Copy)]
enum Elementwise {
    GeluErf = 0,
    GeluTanh = 1,
    Sigmoid = 2,
    Add = 3,
}

impl DispatchBuilder<'_> {
    fn buf(&self, id: ValueId) -> &wgpu::Buffer {
        self.buffer_of[id].as_ref().expect("value without a buffer")
    }

    /// `y = mode(a)`, or `y = a + b` for `Add` (unary modes ignore `b`).
    fn elementwise(
        &self,
        mode: Elementwise,
        a: ValueId,
        b: ValueId,
        y: ValueId,
        len: usize,
    ) -> Result<Dispatch> {
        let max_dim = self.ctx.limits.max_compute_workgroups_per_dimension;
        let bufs = [self.buf(a), self.buf(b), self.buf(y)];
        self.push(
            "elementwise",
            &[word(len), mode as u32],
            &bufs,
            grid_1d(len, max_dim),
        )
    }

    fn push(
        &self,
        kernel: &str,
        params: &[u32],
        bufs: &[&wgpu::Buffer],
        groups: [u32; 3],
    ) -> Result<Dispatch> {
        let max = self.ctx.limits.max_compute_workgroups_per_dimension;
        if groups.iter().any(|&g| g > max) {
            return Err(Error::Plan(format!(
                "kernel `{kernel}` needs {groups:?} workgroups, over this adapter's {max} per dimension"
            )));
        }
        let device = &self.ctx.device;
        let kernel = self.ctx.kernels.get(device, kernel)?;
        let mut words = params.to_vec();
        words.resize(params.len().div_ceil(4).max(1) * 4, 0);
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::cast_slice(&words),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: uniform.as_entire_binding(),
        }];
        for (i, b) in bufs.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry {
                binding: i as u32 + 1,
                resource: b.as_entire_binding(),
            });
        }
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &kernel.layout,
            entries: &entries,
        });
        Ok(Dispatch {
            kernel,
            bind_group,
            groups,
        })
    }

    /// lavapipe (Mesa's llvmpipe) stops any invocation after 65535 loop
    /// iterations in total, silently: refuse plans that would cross it there.
    fn check_loop_budget(&self, kernel: &str, trips: usize, hint: &str) -> Result<()> {
        const SOFTWARE_LOOP_LIMIT: usize = 65_535;
        if self.ctx.is_software() && trips >= SOFTWARE_LOOP_LIMIT {
            return Err(Error::Plan(format!(
                "kernel `{kernel}` would run {trips} loop iterations per invocation; software adapters \
                 such as lavapipe stop at {SOFTWARE_LOOP_LIMIT} and return wrong results. Use {hint}, \
                 a hardware GPU, or --backend cpu"
            )));
        }
        Ok(())
    }

    fn op(&self, op: &Op, variant: LinearVariant) -> Result<Vec<Dispatch>> {
        let max_dim = self.ctx.limits.max_compute_workgroups_per_dimension;
        match *op {
            Op::Linear {
                x,
                w,
                bias,
                y,
                batch,
                m,
                k,
                n,
                w_shared,
                act,
            } => {
                let (kernel, tile) = if k % 4 != 0 {
                    ("linear_small", 8)
                } else {
                    match variant {
                        LinearVariant::Blocked => ("linear_blocked", 32),
                        LinearVariant::Tiled => ("linear_tiled", 64),
                    }
                };
                let params = [
                    word(m),
                    word(k),
                    word(n),
                    act.code(),
                    u32::from(bias.is_some()),
                    word(m * k),
                    if w_shared { 0 } else { word(n * k) },
                    word(m * n),
                ];
                let zeros = self.zeros.clone();
                let bias_buf = bias.map_or(&*zeros, |b| self.buf(b));
                let bufs = [self.buf(x), self.buf(w), bias_buf, self.buf(y)];
                let groups = [
                    n.div_ceil(tile) as u32,
                    m.div_ceil(tile) as u32,
                    batch as u32,
                ];
                Ok(vec![self.push(kernel, &params, &bufs, groups)?])
            }
            Op::Attention {
                qkv,
                y,
                groups,
                tokens,
                heads,
                head_dim,
                causal,
            } => {
                if head_dim > 128 {
                    return Err(Error::Plan(format!(
                        "attention head width {head_dim} is over the GPU kernel's 128"
                    )));
                }
                let params = [
                    word(tokens),
                    word(heads),
                    word(head_dim),
                    u32::from(causal),
                    (1.0 / (head_dim as f32).sqrt()).to_bits(),
                ];
                let vec4 = head_dim % 4 == 0;
                let lanes = if vec4 { head_dim / 4 } else { head_dim };
                // Loop trips per invocation: q load, 4-key blocks, ≤3 single keys, store.
                let trips = 2 * lanes + (tokens / 4 + 3) * (2 * lanes + 1);
                self.check_loop_budget(
                    "attention",
                    trips,
                    "fewer tokens or a head width that is a multiple of 4",
                )?;
                let bufs = [self.buf(qkv), self.buf(y)];
                let g = [tokens.div_ceil(64) as u32, heads as u32, groups as u32];
                let kernel = if vec4 {
                    "attention"
                } else {
                    "attention_scalar"
                };
                Ok(vec![self.push(kernel, &params, &bufs, g)?])
            }
            Op::LayerNorm {
                x,
                gamma,
                beta,
                y,
                rows,
                width,
                eps,
            } => {
                let params = [word(rows), word(width), eps.to_bits()];
                let bufs = [self.buf(x), self.buf(gamma), self.buf(beta), self.buf(y)];
                let (kernel, grid) = match variant {
                    LinearVariant::Blocked => ("layernorm", grid_1d(rows, max_dim)),
                    LinearVariant::Tiled => ("layernorm_wg", grid_1d(rows * 64, max_dim)),
                };
                Ok(vec![self.push(kernel, &params, &bufs, grid)?])
            }
            Op::Gelu { x, y, len, tanh } => {
                let mode = if tanh {
                    Elementwise::GeluTanh
                } else {
                    Elementwise::GeluErf
                };
                Ok(vec![self.elementwise(mode, x, x, y, len)?])
            }
            Op::Sigmoid { x, y, len } => Ok(vec![self.elementwise(
                Elementwise::Sigmoid,
                x,
                x,
                y,
                len,
            )?]),
            Op::Add { a, b, y, len } => {
                Ok(vec![self.elementwise(Elementwise::Add, a, b, y, len)?])
            }
            Op::AddPositions {
                x,
                table,
                y,
                groups,
                tokens,
                width,
            } => {
                let len = groups * tokens * width;
                let params = [
                    word(len),
                    word(tokens),
                    word(width),
                    u32::from(table.is_some()),
                ];
                let zeros = self.zeros.clone();
                let table_buf = table.map_or(&*zeros, |t| self.buf(t));
                let bufs = [self.buf(x), table_buf, self.buf(y)];
                Ok(vec![self.push(
                    "positions",
                    &params,
                    &bufs,
                    grid_1d(len, max_dim),
                )?])
            }
            Op::Patchify {
                x,
                y,
                batch,
                frames,
                height,
                width,
                tubelet,
            } => {
                let len = batch * frames * height * width * 3;
                let params = [
                    word(len),
                    word(frames),
                    word(height),
                    word(width),
                    word(tubelet[0]),
                    word(tubelet[1]),
                    word(tubelet[2]),
                ];
                let bufs = [self.buf(x), self.buf(y)];
                Ok(vec![self.push(
                    "patchify",
                    &params,
                    &bufs,
                    grid_1d(len, max_dim),
                )?])
            }
            Op::FeatureTokens {
                x,
                w,
                b,
                y,
                rows,
                features,
                width,
            } => {
                let len = rows * features * width;
                let params = [word(len), word(features), word(width)];
                let bufs = [self.buf(x), self.buf(w), self.buf(b), self.buf(y)];
                Ok(vec![self.push(
                    "feature_tokens",
                    &params,
                    &bufs,
                    grid_1d(len, max_dim),
                )?])
            }
            Op::MeanPool {
                x,
                y,
                groups,
                tokens,
                width,
                skip_first,
            } => {
                let len = groups * width;
                let params = [word(len), word(tokens), word(width), u32::from(skip_first)];
                let bufs = [self.buf(x), self.buf(y)];
                Ok(vec![self.push(
                    "mean_pool",
                    &params,
                    &bufs,
                    grid_1d(len, max_dim),
                )?])
            }
            Op::Concat {
                ref parts,
                y,
                groups,
                out_width,
            } => {
                let mut out = Vec::new();
                for p in parts {
                    let count = groups * p.len;
                    let params = [
                        word(count),
                        word(p.len),
                        word(p.src_stride),
                        word(p.src_offset),
                        word(out_width),
                        word(p.dst_offset),
                    ];
                    let bufs = [self.buf(p.src), self.buf(y)];
                    out.push(self.push("copy", &params, &bufs, grid_1d(count, max_dim))?);
                }
                Ok(out)
            }
            Op::LstmRecurrent {
                xproj,
                w_hh,
                y,
                batch,
                steps,
                hidden,
            } => {
                if hidden > 1024 {
                    return Err(Error::Plan(format!(
                        "LSTM hidden size {hidden} is over the GPU kernel's 1024"
                    )));
                }
                let trips = steps * hidden.div_ceil(256) * (hidden + 1) + 2;
                self.check_loop_budget(
                    "lstm",
                    trips,
                    "a shorter sequence or a smaller hidden size",
                )?;
                let bufs = [self.buf(xproj), self.buf(w_hh), self.buf(y)];
                Ok(vec![self.push(
                    "lstm",
                    &[word(steps), word(hidden)],
                    &bufs,
                    [batch as u32, 1, 1],
                )?])
            }
        }
    }
}
