//! The fast CPU backend: one file per op, its kernels built for speed
//! (register-tiled GEMM micro-kernels for AVX-512, AVX2 and the baseline
//! chosen at run time, packed weights, Winograd and indirect convolution,
//! explicit SIMD lanes, rayon threads), and the plans that run a graph
//! with them (`CpuPlan`, `SplitPlan`). It is tested against the reference
//! backend (`crate::reference`), whose function it runs for an op without
//! a fast path.

/// Defines a function whose body is compiled three times, for baseline
/// x86-64 (SSE2, 4 lanes: what the build targets), for AVX2 + FMA (8 lanes)
/// and for AVX-512 (16 lanes), and runs the widest the CPU has. For the hot
/// elementwise loops. An `unsafe fn` stays unsafe, with the caller's
/// promise its `# Safety` states.
macro_rules! wide_fn {
    ($(#[$m:meta])* $vis:vis unsafe fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])* $vis unsafe fn $name($($arg: $ty),*) {
            #[inline(always)]
            unsafe fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) {
                    // SAFETY: the caller's promise.
                    unsafe { body($($arg),*) }
                }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features `avx512` is compiled
                    // for; the rest is the caller's promise.
                    return unsafe { avx512($($arg),*) };
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) {
                    // SAFETY: the caller's promise.
                    unsafe { body($($arg),*) }
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU has the features `avx2` is compiled
                    // for; the rest is the caller's promise.
                    return unsafe { avx2($($arg),*) };
                }
            }
            // SAFETY: the caller's promise.
            unsafe { body($($arg),*) }
        }
    };
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$m])* $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features `avx512` is compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU has the features `avx2` is compiled for.
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use wide_fn;

/// Work (values read) below which one thread does the whole op: a rayon
/// hand-off costs more than a small image.
const PARALLEL_WORK: usize = 1 << 16;

/// Runs `row(r, out)` for each `width`-long output row of `y`, on every core
/// where there is enough `work`.
pub(crate) fn for_rows(
    y: &mut [f32],
    width: usize,
    work: usize,
    row: impl Fn(usize, &mut [f32]) + Sync,
) {
    if width == 0 {
        return;
    }
    if work >= PARALLEL_WORK {
        use rayon::prelude::*;
        y.par_chunks_mut(width)
            .enumerate()
            .for_each(|(r, out)| row(r, out));
    } else {
        y.chunks_mut(width)
            .enumerate()
            .for_each(|(r, out)| row(r, out));
    }
}

pub mod add;
pub mod add_positions;
pub mod attention;
pub mod concat;
pub mod conv2d;
pub mod conv_indirect;
pub mod crop_resize;
pub mod depthwise;
pub mod encoder_block;
pub mod feature_tokens;
pub mod gemm;
#[cfg(target_arch = "x86_64")]
pub(crate) mod lanes;
pub mod layer_norm;
pub mod linear;
pub mod lstm_recurrent;
pub mod mean_pool;
pub mod packed;
pub mod patch_embed;
pub mod patchify;
pub mod pool_fast;
pub mod pool_resize;
pub mod scratch;
pub mod softmax;
pub mod split;
pub mod unary;
pub mod vector;
pub mod winograd;

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::graph::{Graph, ValueKind};
use crate::ops::*;
use crate::runtime::options::Resolved;
use crate::runtime::plan::{KernelTime, Plan, RunStats};

/// Elementwise ops over fewer values than this run on one thread: rayon's
/// hand-off (tens of microseconds) costs more than the work.
pub(crate) const PARALLEL_ELEMENTS: usize = 1 << 15;

/// What each op implements on the CPU: its output from the values it reads.
pub trait CpuOp {
    /// Writes the op's output into `y` (already sized, see `OpInfo::output`).
    fn run_cpu(&self, v: &Values, y: &mut [f32]);

    /// The weight the op multiplies through the GEMM micro-kernels, if any:
    /// where it is a constant, the plan packs it once (`Values::weight`).
    fn packed_weight(&self) -> Option<PackedWeight> {
        None
    }
}

macro_rules! cpu_dispatch {
    ($($variant:ident($ty:ident)),* $(,)?) => {
        impl CpuOp for Op {
            fn run_cpu(&self, v: &Values, y: &mut [f32]) {
                match self { $(Op::$variant(o) => o.run_cpu(v, y)),* }
            }

            fn packed_weight(&self) -> Option<PackedWeight> {
                match self { $(Op::$variant(o) => o.packed_weight()),* }
            }
        }
    };
}

/// A weight `[n, k]` (PyTorch's layout) an op reads through the
/// micro-kernels of `cpu::gemm`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PackedWeight {
    /// The weight's value.
    pub w: ValueId,
    /// Output columns.
    pub n: usize,
    /// The reduction length.
    pub k: usize,
    /// A 3 × 3 convolution's weight (`[n, 9 · cin]`) that the plan may
    /// transform for `cpu::winograd` instead (`PlanOptions::cpu_winograd`),
    /// and the tiling it would take.
    pub winograd: Option<winograd::Tiling>,
}

impl PackedWeight {
    /// Fewer output columns than this leave most of a tile empty: such
    /// weights stay in rows, for `matrixmultiply`.
    pub const MIN_WIDTH: usize = 8;

    /// The packing of `w`, or None where it is too narrow to pay.
    pub fn new(w: ValueId, n: usize, k: usize) -> Option<Self> {
        (n >= Self::MIN_WIDTH).then_some(PackedWeight {
            w,
            n,
            k,
            winograd: None,
        })
    }
}
crate::for_each_op!(cpu_dispatch);

/// Read access to a plan's values while one op runs.
pub struct Values<'a> {
    plan: &'a CpuPlan,
    /// Inputs read in place from the caller's memory (`Plan::run_with`).
    borrowed: &'a [(ValueId, &'a [f32])],
}

impl Values<'_> {
    /// The data of value `id`.
    pub fn get(&self, id: ValueId) -> &[f32] {
        match self.borrowed.iter().find(|(i, _)| *i == id) {
            Some((_, d)) => d,
            None => self.plan.get(id),
        }
    }

    /// Weight `id` transformed for `cpu::winograd` when the plan was made,
    /// if it was.
    pub fn winograd(&self, id: ValueId) -> Option<(winograd::Tiling, gemm::Isa, &[f32])> {
        let (tiling, (isa, u)) = self.plan.winograd.get(&id)?;
        Some((*tiling, *isa, u.as_slice()))
    }

    /// Weight `id` as the GEMM reads it: the panels packed when the plan
    /// was made, or its rows where it was not packed.
    pub fn weight(&self, id: ValueId) -> linear::Weight<'_> {
        match self.plan.panels.get(&id) {
            Some((isa, panels)) => linear::Weight::Panels(*isa, panels),
            None => linear::Weight::Rows(self.get(id)),
        }
    }
}

/// A graph made ready for the CPU: every intermediate has a slot. The
/// slots of values read after a run are the plan's own; the others are
/// borrowed from the process's [`scratch`] for the run and handed
/// back, so plans that run one after another (a pipeline's detector, pose
/// sessions and model) hold the largest one's memory, not the sum.
pub struct CpuPlan {
    graph: Graph,
    slot_of: Vec<Option<usize>>,
    slots: Vec<Vec<f32>>,
    /// Each slot's length, and whether the plan keeps it between runs.
    slot_len: Vec<usize>,
    kept: Vec<bool>,
    inputs: BTreeMap<ValueId, Vec<f32>>,
    reads: Vec<ValueId>,
    /// Constant weights packed for the micro-kernels (`CpuOp::packed_weight`).
    panels: BTreeMap<ValueId, Packing>,
    /// Constant 3 × 3 weights transformed for `cpu::winograd`.
    winograd: BTreeMap<ValueId, Transformed>,
    /// Whether a run called from outside rayon's pool moves into it
    /// ([`CpuPlan::execute`]): plans of at least [`POOL_FLOPS`].
    in_pool: bool,
}

/// A plan's work from which a run called from outside rayon's pool moves
/// into it: the move costs a hand-off and a wake-up (tens of microseconds,
/// more than a whole bbox-only run at batch 1, 2 MFLOP), which each op that
/// spreads over the cores would pay otherwise.
const POOL_FLOPS: u64 = 20_000_000;

impl CpuPlan {
    /// Plans `graph`; `reads` are the values `read` may return after a run;
    /// `options` choose among the CPU's kernels (`Resolved::cpu_winograd`).
    pub fn new(graph: &Graph, reads: &[ValueId], options: &Resolved) -> Result<Self> {
        Self::planned(graph, reads, options, true)
    }

    /// Like [`CpuPlan::new`], but `reads` too live in the [`scratch`] pool
    /// and are read only as a run ends ([`CpuPlan::run_into`]): the plan
    /// holds no memory of its values between runs (a [`split`] part, whose
    /// reads are copied into the whole batch's at once).
    pub fn streamed(graph: &Graph, reads: &[ValueId], options: &Resolved) -> Result<Self> {
        Self::planned(graph, reads, options, false)
    }

    fn planned(graph: &Graph, reads: &[ValueId], options: &Resolved, keep: bool) -> Result<Self> {
        let alloc = graph.allocate(reads);
        graph.check_plan_size(&alloc)?;
        let mut kept = vec![false; alloc.slot_len.len()];
        for &r in reads.iter().filter(|_| keep) {
            if let Some(s) = alloc.slot_of[r] {
                kept[s] = true;
            }
        }
        let slots = (alloc.slot_len.iter().zip(&kept))
            .map(|(&n, &k)| if k { vec![0.0; n] } else { Vec::new() })
            .collect();
        // Input buffers are made on the first write_input: runs through
        // run_with read the caller's memory and need none.
        let inputs = BTreeMap::new();
        let (panels, winograd) = pack_weights(graph, options.cpu_winograd);
        Ok(CpuPlan {
            in_pool: graph.flops() >= POOL_FLOPS,
            graph: without_packed(graph, reads, &panels, &winograd),
            slot_of: alloc.slot_of,
            slots,
            slot_len: alloc.slot_len,
            kept,
            inputs,
            reads: reads.to_vec(),
            panels,
            winograd,
        })
    }

    fn get(&self, id: ValueId) -> &[f32] {
        let len = self.graph.values[id].len();
        match &self.graph.values[id].kind {
            ValueKind::Const(d) => d,
            ValueKind::Input => &self.inputs[&id],
            ValueKind::Temp => &self.slots[self.slot_of[id].expect("unallocated value")][..len],
        }
    }
}

/// `graph` without the data of the constants every op reads packed: the
/// kernels read the panels or the Winograd transform instead, and the
/// plan's copy of the graph would keep the weights alive beside them (the
/// detector's 15 MB, its 3 × 3 weights four times over once transformed).
/// A constant some op reads as it is, or the caller reads, keeps its data.
fn without_packed(
    graph: &Graph,
    reads: &[ValueId],
    panels: &BTreeMap<ValueId, Packing>,
    winograd: &BTreeMap<ValueId, Transformed>,
) -> Graph {
    let mut packed = std::collections::BTreeSet::new();
    let mut raw: std::collections::BTreeSet<ValueId> = reads.iter().copied().collect();
    for op in &graph.ops {
        let w = op
            .packed_weight()
            .map(|p| p.w)
            .filter(|w| panels.contains_key(w) || winograd.contains_key(w));
        for id in op.inputs() {
            if Some(id) == w {
                packed.insert(id);
            } else {
                raw.insert(id);
            }
        }
    }
    let mut g = graph.clone();
    for id in packed.difference(&raw) {
        if let ValueKind::Const(_) = g.values[*id].kind {
            g.values[*id].kind = ValueKind::Const(Arc::new(Vec::new()));
        }
    }
    g
}

/// A weight as a kernel reads it, and the tile it is packed for; shared by
/// the plans of one constant (`packed::shared`).
type Packing = (gemm::Isa, Arc<Vec<f32>>);

/// A 3 × 3 weight transformed for `cpu::winograd`, and its tiling.
type Transformed = (winograd::Tiling, Packing);

/// Every constant weight an op asks for, packed for the tile its width
/// takes: `(panels, winograd)`, 3 × 3 weights transformed for
/// `cpu::winograd` into the second when `winograd` is on.
fn pack_weights(
    graph: &Graph,
    winograd: bool,
) -> (BTreeMap<ValueId, Packing>, BTreeMap<ValueId, Transformed>) {
    let (mut panels, mut transformed) = (BTreeMap::new(), BTreeMap::new());
    for p in graph.ops.iter().filter_map(|op| op.packed_weight()) {
        if let ValueKind::Const(d) = &graph.values[p.w].kind {
            let isa = gemm::Isa::for_width(p.n);
            if let Some(tiling) = p.winograd.filter(|_| winograd) {
                transformed.entry(p.w).or_insert_with(|| {
                    let u = packed::shared(d, packed::Form::Winograd(tiling, isa), || {
                        winograd::transform_weight(d, [p.n, p.k / 9], tiling, isa)
                    });
                    (tiling, (isa, u))
                });
            } else {
                panels.entry(p.w).or_insert_with(|| {
                    let form = packed::Form::Panels(isa, p.n, p.k);
                    (
                        isa,
                        packed::shared(d, form, || gemm::pack(d, p.n, p.k, isa.tile().1)),
                    )
                });
            }
        }
    }
    (panels, transformed)
}

impl CpuPlan {
    /// The kernel op `op` runs: its own name, but for the convolutions
    /// that run by Winograd (`--show-plan` and `vitped profile` say which).
    fn kernel(&self, op: &Op) -> &'static str {
        match op {
            Op::Conv2d(c) => match self.winograd.get(&c.w) {
                Some((winograd::Tiling::F2, _)) => "conv2d_winograd_f2",
                Some((winograd::Tiling::F4, _)) => "conv2d_winograd_f4",
                None => op.name(),
            },
            _ => op.name(),
        }
    }

    /// Every op once, inputs in `borrowed` read in place, the rest from
    /// the plan; on a thread of rayon's pool where the plan is large enough.
    /// Called from outside it, every op that spreads over the cores would
    /// hand its work to the pool and sleep until it is done, a wake-up per
    /// op (MoveNet's 75 convolutions on one crop spent a third of their
    /// time so); the run moves into the pool once instead.
    fn execute(&mut self, borrowed: &[(ValueId, &[f32])], out: &mut [(ValueId, &mut [f32])]) {
        if self.in_pool {
            in_pool(|| self.execute_here(borrowed, out))
        } else {
            self.execute_here(borrowed, out)
        }
    }

    /// The ops, then each of `out` copied from its value before the
    /// borrowed slots go back.
    fn execute_here(&mut self, borrowed: &[(ValueId, &[f32])], out: &mut [(ValueId, &mut [f32])]) {
        self.borrow_slots();
        for i in 0..self.graph.ops.len() {
            self.run_op(i, borrowed);
        }
        let values = Values {
            plan: self,
            borrowed,
        };
        for (id, to) in out.iter_mut() {
            to.copy_from_slice(values.get(*id));
        }
        self.return_slots();
    }

    /// Runs with `inputs` read in place, and copies each read value of
    /// `out` into its slice (of the value's length) as the run ends: the
    /// way a [`CpuPlan::streamed`] plan is read.
    ///
    /// # Errors
    /// An input or an output of the wrong length, or not the plan's.
    pub fn run_into(
        &mut self,
        inputs: &[(ValueId, &[f32])],
        out: &mut [(ValueId, &mut [f32])],
    ) -> Result<()> {
        for (id, data) in inputs {
            self.graph.check_input(*id, data.len())?;
        }
        if inputs.is_empty() {
            self.graph.zero_unwritten_inputs(&mut self.inputs);
        }
        for (id, to) in out.iter() {
            if !self.reads.contains(id) || self.graph.values[*id].len() != to.len() {
                return Err(Error::Plan(format!(
                    "value {id} was not planned for reading into {} values",
                    to.len()
                )));
            }
        }
        self.execute(inputs, out);
        Ok(())
    }

    /// The slots not kept, from the scratch pool.
    fn borrow_slots(&mut self) {
        for (s, &n) in self.slot_len.iter().enumerate() {
            if !self.kept[s] {
                self.slots[s] = scratch::take(n);
            }
        }
    }

    /// The slots not kept, back to the scratch pool.
    fn return_slots(&mut self) {
        for (s, slot) in self.slots.iter_mut().enumerate() {
            if !self.kept[s] {
                scratch::give(std::mem::take(slot));
            }
        }
    }

    /// Op `i` into its output slot.
    fn run_op(&mut self, i: usize, borrowed: &[(ValueId, &[f32])]) {
        let y_id = self.graph.ops[i].output_id();
        let slot = self.slot_of[y_id].expect("op output must be an intermediate");
        let len = self.graph.values[y_id].len();
        // The output slot never holds an input of the same op (see Graph::allocate).
        let mut out = std::mem::take(&mut self.slots[slot]);
        let values = Values {
            plan: self,
            borrowed,
        };
        self.graph.ops[i].run_cpu(&values, &mut out[..len]);
        self.slots[slot] = out;
    }
}

impl Plan for CpuPlan {
    fn kernels(&self) -> Vec<Vec<&'static str>> {
        self.graph
            .ops
            .iter()
            .map(|op| vec![self.kernel(op)])
            .collect()
    }

    fn write_input(&mut self, id: ValueId, data: &[f32]) -> Result<()> {
        self.graph.check_input(id, data.len())?;
        let buf = self
            .inputs
            .entry(id)
            .or_insert_with(|| vec![0.0; data.len()]);
        buf.copy_from_slice(data);
        Ok(())
    }

    fn run(&mut self) -> Result<RunStats> {
        self.graph.zero_unwritten_inputs(&mut self.inputs);
        self.execute(&[], &mut []);
        Ok(RunStats::default())
    }

    fn run_with(&mut self, inputs: &[(ValueId, &[f32])]) -> Result<RunStats> {
        self.run_into(inputs, &mut [])?;
        Ok(RunStats::default())
    }

    fn profile(&mut self) -> Result<Vec<KernelTime>> {
        self.graph.zero_unwritten_inputs(&mut self.inputs);
        // Where a run is (`CpuPlan::execute`).
        if self.in_pool {
            Ok(in_pool(|| self.profile_here()))
        } else {
            Ok(self.profile_here())
        }
    }

    fn read(&self, id: ValueId) -> Result<&[f32]> {
        // A streamed plan's reads are gone once the run ends.
        let streamed = |id: ValueId| {
            matches!(self.graph.values[id].kind, ValueKind::Temp)
                && self.slot_of[id].is_some_and(|s| !self.kept[s])
        };
        if !self.reads.contains(&id) || streamed(id) {
            return Err(Error::Plan(format!(
                "value {id} was not planned for reading"
            )));
        }
        Ok(self.get(id))
    }
}

impl CpuPlan {
    /// Every op once, each timed.
    fn profile_here(&mut self) -> Vec<KernelTime> {
        let mut times = Vec::with_capacity(self.graph.ops.len());
        self.borrow_slots();
        for i in 0..self.graph.ops.len() {
            let t0 = std::time::Instant::now();
            self.run_op(i, &[]);
            times.push(KernelTime {
                op: i,
                kernel: self.kernel(&self.graph.ops[i]),
                seconds: t0.elapsed().as_secs_f64(),
            });
        }
        self.return_slots();
        times
    }
}

/// `f` on a thread of rayon's pool: where it is called, if that is one,
/// else handed to the pool once (the caller waits).
fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        rayon::scope(|_| f())
    }
}
