//! A graph made executable on a device: every buffer, the one uniform buffer
//! holding all dispatches' parameters, every bind group and pipeline are
//! created here, once. A run writes the inputs, encodes one compute pass,
//! submits once and reads the requested values back.

use std::collections::HashSet;
use std::num::NonZeroU64;
use std::sync::Arc;

use wgpu::util::DeviceExt;

use super::context::GpuContext;
use super::kernel::{Binding, Launch, Target};
use super::lower::{lower, Lowered};
use super::pipelines::Pipeline;
use crate::error::{Error, Result};
use crate::graph::{Graph, ValueKind};
use crate::ops::ValueId;
use crate::runtime::options::Resolved;
use crate::runtime::plan::{KernelTime, Plan, RunStats};

pub(super) struct Dispatch {
    pub(super) pipeline: Arc<Pipeline>,
    pub(super) bind_group: wgpu::BindGroup,
    pub(super) groups: [u32; 3],
    /// The op it computes (index in `Graph::ops`) and its kernel, for profiles.
    pub(super) op: usize,
    pub(super) kernel: &'static str,
}

/// Maps `slice` for `mode` and waits for it (and for submission `index`
/// where given). A device that does not finish in time, refuses the work or
/// reports an error leaves the plan `broken`: the buffer may still be in
/// use. `what` names the mapping in the other errors.
pub(super) fn map_and_wait(
    ctx: &GpuContext,
    timeout: std::time::Duration,
    broken: &mut Option<String>,
    slice: wgpu::BufferSlice<'_>,
    mode: wgpu::MapMode,
    index: Option<wgpu::SubmissionIndex>,
    what: &str,
) -> Result<()> {
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(mode, move |r| {
        let _ = tx.send(r);
    });
    let waited = ctx.device.poll(wgpu::PollType::Wait {
        submission_index: index,
        timeout: Some(timeout),
    });
    if let Err(e) = waited {
        let why = match e {
            wgpu::PollError::Timeout => format!(
                "the device did not finish a run within {:.3} s (PlanOptions::gpu_timeout sets the limit)",
                timeout.as_secs_f64()
            ),
            wgpu::PollError::WrongSubmissionIndex(..) => match ctx.take_error() {
                Err(lost) => format!("the device refused the run: {lost}"),
                Ok(()) => "the device refused the run: it was lost or destroyed".into(),
            },
        };
        *broken = Some(why.clone());
        return Err(Error::Gpu(why));
    }
    if let Err(e) = ctx.take_error() {
        *broken = Some(e.to_string());
        return Err(e);
    }
    rx.recv()
        .map_err(|_| Error::Gpu(format!("{what} was dropped")))?
        .map_err(|e| Error::Gpu(format!("{what} failed: {e}")))
}

/// The buffers every plan has besides the values'.
struct FixedBuffers<'a> {
    zeros: &'a wgpu::Buffer,
    scratch: &'a wgpu::Buffer,
    uniform: &'a wgpu::Buffer,
}

/// A graph made executable on a GPU (see the module docs).
pub struct GpuPlan {
    pub(super) ctx: Arc<GpuContext>,
    /// The buffer holding each value (slots are shared between dead values).
    buffer_of: Vec<Option<Arc<wgpu::Buffer>>>,
    names: Vec<String>,
    inputs: Vec<(ValueId, usize)>,
    pub(super) dispatches: Vec<Dispatch>,
    /// Constants stored as f16.
    f16_values: usize,
    /// (value, offset in the staging buffer, length) of every value read back.
    reads: Vec<(ValueId, usize, usize)>,
    /// The values of the last run, in the order of `reads`.
    results: Vec<Vec<f32>>,
    staging: wgpu::Buffer,
    timestamps: Option<(wgpu::QuerySet, wgpu::Buffer, u64)>,
    /// Set when a run did not finish: the staging buffer may still be in use.
    pub(super) broken: Option<String>,
    /// Inputs are written through a mapping of their own buffers, not
    /// `write_buffer` (unified memory: one copy instead of two).
    mapped_inputs: bool,
    /// How long a run may take.
    pub(super) timeout: std::time::Duration,
    /// The kernels of each op, in op order.
    kernels: Vec<Vec<&'static str>>,
}

/// Storage buffers are at least 16 bytes and a multiple of 16, so that any
/// kernel may view them as `array<vec4<f32>>`.
fn padded_bytes(len: usize) -> u64 {
    ((len * 4).max(16).div_ceil(16) * 16) as u64
}

impl GpuPlan {
    /// Allocates every buffer, the uniform buffer, bind groups and pipelines
    /// for `graph`, made with the `options` resolved for this device
    /// ([`crate::Backend::plan`] resolves them; with `f16_weights`, the
    /// weights of linear layers are stored as f16 and widened in the kernel:
    /// half the weight memory and bandwidth, arithmetic in f32).
    ///
    /// # Errors
    /// [`Error::Plan`] for a plan over the device's or `docs/LIMITS.md`'s
    /// sizes, [`Error::Gpu`] when a kernel does not compile.
    pub fn new(
        ctx: &Arc<GpuContext>,
        graph: &Graph,
        reads: &[ValueId],
        options: &Resolved,
    ) -> Result<Self> {
        let device = &ctx.device;
        let used = Self::used(graph, reads);
        Self::check_sizes(ctx, graph, &used)?;
        graph.check_plan_size(&graph.allocate(reads))?;
        let facts = ctx.facts();
        let target = Target::new(
            &facts,
            options,
            ctx.limits.max_compute_workgroups_per_dimension,
        );
        let Lowered {
            launches,
            op_of,
            f16: half,
            bound,
        } = lower(graph, reads, &target, options.f16_weights)?;
        let kernels = Lowered::kernels_of(&launches, &op_of, graph.ops.len());
        let mapped_inputs = options.mapped_inputs && facts.mappable;

        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let buffer_of = Self::value_buffers(ctx, graph, reads, &half, &used, mapped_inputs);
        let storage = |label, len| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: padded_bytes(len),
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: false,
            })
        };
        let zeros = storage("zeros", 4);
        let scratch = storage("scratch", Self::scratch_len(ctx, &launches)?);
        let (uniform, offsets) = Self::uniforms(ctx, &launches);
        let fixed = FixedBuffers {
            zeros: &zeros,
            scratch: &scratch,
            uniform: &uniform,
        };
        let dispatches = Self::bind(ctx, &launches, &bound, &op_of, &buffer_of, &fixed, &offsets)?;
        let (reads, staging, timestamps) = Self::readback(ctx, graph, reads);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Gpu(format!("planning failed: {e}")));
        }
        let inputs = graph
            .inputs
            .iter()
            .map(|&(_, id)| (id, graph.values[id].len()))
            .collect();
        Ok(GpuPlan {
            ctx: ctx.clone(),
            buffer_of,
            names: graph.values.iter().map(|v| v.name.clone()).collect(),
            inputs,
            dispatches,
            f16_values: half.len(),
            results: vec![Vec::new(); reads.len()],
            reads,
            staging,
            timestamps,
            broken: None,
            mapped_inputs,
            timeout: options.gpu_timeout,
            kernels,
        })
    }

    /// Every value the plan holds fits one storage binding of the adapter.
    fn check_sizes(ctx: &GpuContext, graph: &Graph, used: &[bool]) -> Result<()> {
        let max_binding = ctx.limits.max_storage_buffer_binding_size;
        for (id, v) in graph.values.iter().enumerate() {
            let bytes = (v.len() as u64).saturating_mul(4);
            if used[id] && bytes > max_binding {
                return Err(Error::Capacity {
                    what: format!(
                        "tensor `{}` {}",
                        v.name,
                        crate::io::tensor::shape_str(&v.shape)
                    ),
                    needs_mib: bytes >> 20,
                    limit: "this adapter's largest storage binding".into(),
                    limit_mib: max_binding >> 20,
                    hint: "use a smaller batch".into(),
                });
            }
        }
        Ok(())
    }

    /// The largest scratch any launch asks for, in f32, checked against the
    /// adapter's binding limit.
    fn scratch_len(ctx: &GpuContext, launches: &[Launch]) -> Result<usize> {
        let max_binding = ctx.limits.max_storage_buffer_binding_size;
        let len = launches
            .iter()
            .flat_map(|l| &l.bindings)
            .filter_map(|(_, b)| match b {
                Binding::Scratch(n) => Some(*n),
                _ => None,
            })
            .max()
            .unwrap_or(0);
        if (len as u64).saturating_mul(4) > max_binding {
            return Err(Error::Capacity {
                what: "an op's scratch".into(),
                needs_mib: (len as u64 * 4) >> 20,
                limit: "this adapter's largest storage binding".into(),
                limit_mib: max_binding >> 20,
                hint: "use a smaller batch".into(),
            });
        }
        Ok(len)
    }

    /// A bind group per launch: its slice of the uniform buffer, then its buffers.
    fn bind(
        ctx: &GpuContext,
        launches: &[Launch],
        bound: &[Vec<(u32, Binding)>],
        op_of: &[usize],
        buffer_of: &[Option<Arc<wgpu::Buffer>>],
        fixed: &FixedBuffers,
        offsets: &[(u64, u64)],
    ) -> Result<Vec<Dispatch>> {
        let device = &ctx.device;
        let mut dispatches = Vec::with_capacity(launches.len());
        for (((l, &(offset, size)), &op), bound) in
            launches.iter().zip(offsets).zip(op_of).zip(bound)
        {
            let pipeline = ctx.pipelines.get(device, l.kernel, &l.constants)?;
            let mut entries = vec![wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: fixed.uniform,
                    offset,
                    size: NonZeroU64::new(size),
                }),
            }];
            for &(binding, b) in bound {
                let buffer = match b {
                    Binding::Value(id) => buffer_of[id]
                        .as_deref()
                        .ok_or_else(|| Error::Plan(format!("value {id} has no buffer")))?,
                    Binding::Zeros => fixed.zeros,
                    Binding::Scratch(_) => fixed.scratch,
                };
                entries.push(wgpu::BindGroupEntry {
                    binding,
                    resource: buffer.as_entire_binding(),
                });
            }
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(l.kernel.name),
                layout: &pipeline.layout,
                entries: &entries,
            });
            dispatches.push(Dispatch {
                pipeline,
                bind_group,
                groups: l.groups,
                op,
                kernel: l.kernel.name,
            });
        }

        Ok(dispatches)
    }

    /// Where each read value lands in the staging buffer, the buffer, and the
    /// timestamp queries (after the values) where the adapter has them.
    #[allow(clippy::type_complexity)]
    fn readback(
        ctx: &GpuContext,
        graph: &Graph,
        reads: &[ValueId],
    ) -> (
        Vec<(ValueId, usize, usize)>,
        wgpu::Buffer,
        Option<(wgpu::QuerySet, wgpu::Buffer, u64)>,
    ) {
        let device = &ctx.device;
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
        let timestamps = device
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
        (reads, staging, timestamps)
    }

    /// Which values the plan holds: those its ops read or write and those read back.
    fn used(graph: &Graph, reads: &[ValueId]) -> Vec<bool> {
        let mut used = vec![false; graph.values.len()];
        for op in &graph.ops {
            for v in op.inputs() {
                used[v] = true;
            }
            used[op.output_id()] = true;
        }
        for &(_, id) in &graph.inputs {
            used[id] = true;
        }
        for &id in reads {
            used[id] = true;
        }
        used
    }

    /// One buffer per input and constant, and the shared slots of the intermediates.
    fn value_buffers(
        ctx: &GpuContext,
        graph: &Graph,
        reads: &[ValueId],
        half: &HashSet<ValueId>,
        used: &[bool],
        mapped_inputs: bool,
    ) -> Vec<Option<Arc<wgpu::Buffer>>> {
        let device = &ctx.device;
        let alloc = graph.allocate(reads);
        let storage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let input_usage = if mapped_inputs {
            storage | wgpu::BufferUsages::MAP_WRITE
        } else {
            storage
        };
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
        graph
            .values
            .iter()
            .enumerate()
            .map(|(id, v)| match &v.kind {
                // Constants a pass left unread (folded or packed) are not uploaded.
                ValueKind::Const(_) if !used[id] => None,
                ValueKind::Temp => alloc.slot_of[id].map(|s| slots[s].clone()),
                ValueKind::Input => Some(Arc::new(device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&v.name),
                    size: padded_bytes(v.len()),
                    usage: input_usage,
                    mapped_at_creation: false,
                }))),
                ValueKind::Const(data) if half.contains(&id) => {
                    let mut bytes: Vec<u8> = data
                        .iter()
                        .flat_map(|&v| half::f16::from_f32(v).to_le_bytes())
                        .collect();
                    bytes.resize(padded_bytes(data.len().div_ceil(2)) as usize, 0);
                    Some(Arc::new(device.create_buffer_init(
                        &wgpu::util::BufferInitDescriptor {
                            label: Some(&v.name),
                            contents: &bytes,
                            usage: storage,
                        },
                    )))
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
            })
            .collect()
    }

    /// Every launch's parameters in one uniform buffer, each at an offset the
    /// adapter accepts; returns the buffer and each launch's (offset, size).
    fn uniforms(ctx: &GpuContext, launches: &[Launch]) -> (wgpu::Buffer, Vec<(u64, u64)>) {
        let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as usize;
        let mut bytes = Vec::new();
        let mut offsets = Vec::with_capacity(launches.len());
        for l in launches {
            let at = bytes.len().div_ceil(align) * align;
            let size = l.params.len().max(4).div_ceil(16) * 16;
            bytes.resize(at, 0);
            bytes.extend_from_slice(&l.params);
            bytes.resize(at + size, 0);
            offsets.push((at as u64, size as u64));
        }
        bytes.resize(bytes.len().max(16), 0);
        let buffer = ctx
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("params"),
                contents: &bytes,
                usage: wgpu::BufferUsages::UNIFORM,
            });
        (buffer, offsets)
    }

    /// Seconds of the last compute pass from the timestamps in `view`.
    fn pass_seconds(&self, view: &[u8]) -> Option<f64> {
        let (_, _, at) = self.timestamps.as_ref()?;
        let at = *at as usize;
        let t0 = u64::from_le_bytes(view[at..at + 8].try_into().ok()?);
        let t1 = u64::from_le_bytes(view[at + 8..at + 16].try_into().ok()?);
        let period = self.ctx.queue.get_timestamp_period() as f64;
        Some(t1.saturating_sub(t0) as f64 * period * 1e-9)
    }

    fn encode(&self) -> wgpu::CommandBuffer {
        let mut enc = self
            .ctx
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
                pass.set_pipeline(&d.pipeline.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
                pass.dispatch_workgroups(d.groups[0], d.groups[1], d.groups[2]);
            }
        }
        for &(id, at, len) in &self.reads {
            if let Some(buf) = &self.buffer_of[id] {
                enc.copy_buffer_to_buffer(
                    buf,
                    0,
                    &self.staging,
                    (at * 4) as u64,
                    Some((len * 4) as u64),
                );
            }
        }
        if let Some((set, resolve, at)) = &self.timestamps {
            enc.resolve_query_set(set, 0..2, resolve, 0);
            enc.copy_buffer_to_buffer(resolve, 0, &self.staging, *at, Some(16));
        }
        enc.finish()
    }
}

impl GpuPlan {
    /// An error once a run has failed: its buffers may still be in use.
    pub(super) fn check_runnable(&self) -> Result<()> {
        match &self.broken {
            Some(why) => Err(Error::Gpu(format!(
                "this plan cannot run again: {why}; plan the model again"
            ))),
            None => Ok(()),
        }
    }

    /// `data` into `buf` through a mapping: the device is idle between runs
    /// (each run waits for its submission), so the map resolves at once.
    fn write_mapped(&mut self, buf: &wgpu::Buffer, data: &[f32]) -> Result<()> {
        let slice = buf.slice(..(data.len() * 4) as u64);
        let what = "mapping an input buffer";
        map_and_wait(
            &self.ctx,
            self.timeout,
            &mut self.broken,
            slice,
            wgpu::MapMode::Write,
            None,
            what,
        )?;
        slice
            .get_mapped_range_mut()
            .map_err(|e| Error::Gpu(format!("an input buffer could not be mapped: {e}")))?
            .copy_from_slice(bytemuck::cast_slice(data));
        buf.unmap();
        Ok(())
    }

    /// Whether inputs are written through mappings of their buffers (on
    /// unified memory, where the device has `MAPPABLE_PRIMARY_BUFFERS`) or
    /// through the queue's staging copy.
    pub fn mapped_inputs(&self) -> bool {
        self.mapped_inputs
    }

    /// Writes inputs through the queue's staging copy from now on (the path
    /// of discrete GPUs), for tests and measurements on unified memory.
    pub fn use_staging_writes(&mut self) {
        self.mapped_inputs = false;
    }

    /// How many constants the plan stores as f16 ([`crate::runtime::options::PlanOptions::f16_weights`]).
    pub fn f16_values(&self) -> usize {
        self.f16_values
    }
}

impl Plan for GpuPlan {
    fn kernels(&self) -> Vec<Vec<&'static str>> {
        self.kernels.clone()
    }

    fn dispatches(&self) -> Option<usize> {
        Some(self.dispatches.len())
    }

    fn write_input(&mut self, id: ValueId, data: &[f32]) -> Result<()> {
        let name = self.names.get(id).map_or("?", String::as_str);
        let Some(&(_, len)) = self.inputs.iter().find(|(i, _)| *i == id) else {
            return Err(Error::Plan(format!(
                "value {id} (`{name}`) is not an input"
            )));
        };
        if len != data.len() {
            return Err(Error::input(
                name,
                format!("the plan holds {len} values, {} were given", data.len()),
            ));
        }
        let buf = self.buffer_of[id]
            .as_ref()
            .expect("inputs have buffers")
            .clone();
        if self.mapped_inputs && !data.is_empty() {
            return self.write_mapped(&buf, data);
        }
        self.ctx
            .queue
            .write_buffer(&buf, 0, bytemuck::cast_slice(data));
        Ok(())
    }

    /// One submission: every dispatch in one compute pass, then the readback copies.
    fn run(&mut self) -> Result<RunStats> {
        self.check_runnable()?;
        let ctx = self.ctx.clone();
        ctx.take_error()?;
        let index = ctx.queue.submit([self.encode()]);
        let slice = self.staging.slice(..);
        map_and_wait(
            &ctx,
            self.timeout,
            &mut self.broken,
            slice,
            wgpu::MapMode::Read,
            Some(index),
            "readback",
        )?;
        let kernel_seconds = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("readback failed: {e}")))?;
            for (out, &(_, at, len)) in self.results.iter_mut().zip(&self.reads) {
                out.clear();
                out.extend_from_slice(bytemuck::cast_slice::<u8, f32>(
                    &view[at * 4..(at + len) * 4],
                ));
            }
            self.pass_seconds(&view)
        };
        self.staging.unmap();
        Ok(RunStats { kernel_seconds })
    }

    fn profile(&mut self) -> Result<Vec<KernelTime>> {
        self.time_dispatches()
    }

    fn read(&self, id: ValueId) -> Result<&[f32]> {
        self.reads
            .iter()
            .position(|r| r.0 == id)
            .map(|i| &self.results[i][..])
            .ok_or_else(|| Error::Plan(format!("value {id} was not planned for reading")))
    }
}
