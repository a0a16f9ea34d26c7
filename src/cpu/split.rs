//! A batch cut into parts, each a whole [`CpuPlan`] of its own, run side by
//! side: rayon hands the parts out, so a thread whose core is busy with
//! another process takes fewer of them (`PlanOptions::cpu_parts_per_thread`). For models whose ops are small this
//! beats spreading every op across the threads: one hand-off per run instead
//! of one per op (rayon's costs tens of microseconds, and a batch-32 run of
//! the bbox-only preset is 25 ops of 20-150 µs).

use std::collections::BTreeMap;

use rayon::prelude::*;

use super::CpuPlan;
use crate::error::{Error, Result};
use crate::graph::Graph;
use crate::ops::ValueId;
use crate::runtime::options::Resolved;
use crate::runtime::plan::{Plan, RunStats};

/// Samples a part holds at least when there are more parts than threads
/// and a sample is less than [`MIN_PART_FLOPS`] of work (a larger sample is
/// a part alone: MoveNet's crops, 540 MFLOP each, ran a fifth faster one
/// a part than four, their intermediates staying in the cache), and work:
/// below it, each op's fixed cost (tens of microseconds for a
/// hand-off and a small GEMM's set-up, times some 25 ops) costs more than
/// the balance wins (bbox-only at batch 32, 2.1 MFLOP a sample, ran 9,700
/// clips/s as 2 parts and 6,700 as 8 on 2 cores).
const MIN_PART_SAMPLES: usize = 4;
const MIN_PART_FLOPS: u64 = 20_000_000;

/// How many parts a CPU batch is cut into: `per_thread` per thread while
/// each keeps [`MIN_PART_SAMPLES`] and [`MIN_PART_FLOPS`] (`flops` is the
/// whole batch's), a multiple of the threads so that idle threads finish
/// together, never fewer than one per thread, never more than the samples.
pub fn split_parts(batch: usize, threads: usize, per_thread: usize, flops: u64) -> usize {
    let per_sample = (flops / batch.max(1) as u64).max(1);
    let min_samples = MIN_PART_FLOPS.div_ceil(per_sample) as usize;
    let floor = if per_sample >= MIN_PART_FLOPS {
        1
    } else {
        MIN_PART_SAMPLES
    };
    let fit = batch / min_samples.max(floor);
    let parts = (threads * per_thread.max(1)).min(fit);
    if parts <= threads {
        return threads.min(batch);
    }
    parts / threads * threads
}

/// The split plan of `whole` (built for `batch` samples) where the options
/// and the threads call for one: parts of equal size, the first ones one
/// sample larger where it does not divide, each graph made by `part_graph`
/// (the builder, with the backend's passes applied). None: plan it whole.
///
/// # Errors
/// `part_graph`'s, and a part's plan's.
pub fn cut(
    whole: &Graph,
    batch: usize,
    reads: &[ValueId],
    options: &Resolved,
    part_graph: impl Fn(usize) -> Result<Graph>,
) -> Result<Option<SplitPlan>> {
    let threads = rayon::current_num_threads();
    let parts = split_parts(batch, threads, options.cpu_parts_per_thread, whole.flops());
    if !options.cpu_split || parts < 2 {
        return Ok(None);
    }
    let graphs = (0..parts)
        .map(|i| batch / parts + usize::from(i < batch % parts))
        .map(|b| Ok((part_graph(b)?, b)))
        .collect::<Result<Vec<_>>>()?;
    SplitPlan::new(whole, graphs, reads, options)
}

/// One part: its plan, its samples, and its ids of the whole plan's values.
struct Part {
    plan: CpuPlan,
    samples: usize,
    /// Whole-graph input id → this part's, and whether the part reads it
    /// whole (an input every sample shares: the pose estimator's frame, of
    /// which each crop is cut) rather than its samples' rows.
    inputs: BTreeMap<ValueId, (ValueId, bool)>,
    /// Whole-graph read id → this part's.
    reads: BTreeMap<ValueId, ValueId>,
}

/// The CPU plan of a batch run as parts (see the module docs).
pub struct SplitPlan {
    parts: Vec<Part>,
    batch: usize,
    /// Each read value of the whole batch, gathered after a run.
    gathered: BTreeMap<ValueId, Vec<f32>>,
}

impl SplitPlan {
    /// `whole` is the graph of the whole batch (its ids are the plan's), and
    /// `parts` the graphs of the parts with their sample counts, in batch
    /// order, built by the same builder. An input a part has whole is
    /// shared by every sample. None when a part's other inputs or its reads
    /// are not the whole graph's cut by samples (then the whole graph must
    /// be planned as one).
    pub fn new(
        whole: &Graph,
        parts: Vec<(Graph, usize)>,
        reads: &[ValueId],
        options: &Resolved,
    ) -> Result<Option<Self>> {
        let batch: usize = parts.iter().map(|p| p.1).sum();
        if batch == 0 {
            return Ok(None);
        }
        let name_of: BTreeMap<ValueId, &String> =
            whole.outputs.iter().map(|(n, &id)| (id, n)).collect();
        let mut out = Vec::with_capacity(parts.len());
        for (g, samples) in parts {
            let cut = |whole_id: ValueId, part_id: ValueId| {
                whole.values[whole_id].len() / batch * samples == g.values[part_id].len()
                    && whole.values[whole_id].len().is_multiple_of(batch)
            };
            let whole_len =
                |id: ValueId, pid: ValueId| whole.values[id].len() == g.values[pid].len();
            let mut inputs = BTreeMap::new();
            for (name, id) in &whole.inputs {
                match g.inputs.iter().find(|(n, _)| n == name) {
                    // A part has fewer samples than the batch, so an input
                    // of the same length is not one of samples.
                    Some(&(_, pid)) if whole_len(*id, pid) => inputs.insert(*id, (pid, true)),
                    Some(&(_, pid)) if cut(*id, pid) => inputs.insert(*id, (pid, false)),
                    _ => return Ok(None),
                };
            }
            let mut part_reads = BTreeMap::new();
            for id in reads {
                match name_of.get(id).and_then(|n| g.outputs.get(*n)) {
                    Some(&pid) if cut(*id, pid) => part_reads.insert(*id, pid),
                    _ => return Ok(None),
                };
            }
            let ids: Vec<ValueId> = part_reads.values().copied().collect();
            out.push(Part {
                plan: CpuPlan::streamed(&g, &ids, options)?,
                samples,
                inputs,
                reads: part_reads,
            });
        }
        let gathered = reads
            .iter()
            .map(|&id| (id, vec![0.0; whole.values[id].len()]))
            .collect();
        Ok(Some(SplitPlan {
            parts: out,
            batch,
            gathered,
        }))
    }

    /// How many parts run side by side.
    pub fn part_count(&self) -> usize {
        self.parts.len()
    }
}

impl Plan for SplitPlan {
    fn parts(&self) -> usize {
        self.parts.len()
    }

    fn kernels(&self) -> Vec<Vec<&'static str>> {
        self.parts
            .first()
            .map_or_else(Vec::new, |p| p.plan.kernels())
    }

    fn write_input(&mut self, id: ValueId, data: &[f32]) -> Result<()> {
        let cut = self.cut(id, data)?;
        for (p, (pid, rows)) in self.parts.iter_mut().zip(cut) {
            p.plan.write_input(pid, rows)?;
        }
        Ok(())
    }

    fn run(&mut self) -> Result<RunStats> {
        // Each part reads what write_input gave it.
        self.run_parts(self.parts.len(), &[])
    }

    fn run_with(&mut self, inputs: &[(ValueId, &[f32])]) -> Result<RunStats> {
        self.run_parts(self.parts.len(), inputs)
    }

    fn run_first(
        &mut self,
        samples: usize,
        inputs: &[(ValueId, &[f32])],
    ) -> Option<Result<RunStats>> {
        let mut held = 0;
        let parts = 1 + self.parts.iter().position(|p| {
            held += p.samples;
            held >= samples
        })?;
        (held == samples).then(|| self.run_parts(parts, inputs))
    }

    fn read(&self, id: ValueId) -> Result<&[f32]> {
        self.gathered
            .get(&id)
            .map(Vec::as_slice)
            .ok_or_else(|| Error::Plan(format!("value {id} was not planned for reading")))
    }
}

impl SplitPlan {
    /// The first `parts` parts, each reading its samples' rows of the
    /// caller's inputs in place (none: those written before).
    fn run_parts(&mut self, parts: usize, inputs: &[(ValueId, &[f32])]) -> Result<RunStats> {
        let mut cuts: Vec<Vec<(ValueId, &[f32])>> = vec![Vec::new(); self.parts.len()];
        for (id, data) in inputs {
            for (cut, part) in cuts.iter_mut().zip(self.cut(*id, data)?) {
                cut.push(part);
            }
        }
        let outs = part_outputs(&self.parts, &mut self.gathered, self.batch);
        self.parts[..parts]
            .par_iter_mut()
            .zip(cuts.par_iter())
            .zip(outs)
            .map(|((p, cut), mut out)| p.plan.run_into(cut, &mut out))
            .collect::<Result<Vec<()>>>()?;
        Ok(RunStats::default())
    }

    /// Input `id`'s rows of each part (all of it where the parts share
    /// it), with the part's id of that input.
    fn cut<'d>(&self, id: ValueId, data: &'d [f32]) -> Result<Vec<(ValueId, &'d [f32])>> {
        let shared = self.parts.first().and_then(|p| p.inputs.get(&id));
        if let Some(&(_, true)) = shared {
            return Ok(self.parts.iter().map(|p| (p.inputs[&id].0, data)).collect());
        }
        if !data.len().is_multiple_of(self.batch) {
            return Err(Error::input(
                format!("value {id}"),
                format!(
                    "{} values do not split into {} samples",
                    data.len(),
                    self.batch
                ),
            ));
        }
        let per = data.len() / self.batch;
        let mut at = 0;
        let mut out = Vec::with_capacity(self.parts.len());
        for p in &self.parts {
            let Some(&(pid, _)) = p.inputs.get(&id) else {
                return Err(Error::Plan(format!("value {id} is not an input")));
            };
            out.push((pid, &data[at..at + p.samples * per]));
            at += p.samples * per;
        }
        Ok(out)
    }
}

/// Each part's share of every read value of the whole batch, with the
/// part's id of it: where its plan copies its reads as its run ends (its
/// own are in the scratch pool, `CpuPlan::streamed`).
fn part_outputs<'g>(
    parts: &[Part],
    gathered: &'g mut BTreeMap<ValueId, Vec<f32>>,
    batch: usize,
) -> Vec<Vec<(ValueId, &'g mut [f32])>> {
    let mut outs: Vec<Vec<(ValueId, &mut [f32])>> = parts.iter().map(|_| Vec::new()).collect();
    for (id, buf) in gathered.iter_mut() {
        let per = buf.len() / batch;
        let mut rest = buf.as_mut_slice();
        for (p, out) in parts.iter().zip(&mut outs) {
            let (mine, tail) = std::mem::take(&mut rest).split_at_mut(p.samples * per);
            out.push((p.reads[id], mine));
            rest = tail;
        }
    }
    outs
}

#[cfg(test)]
mod tests {
    use super::split_parts;

    #[test]
    fn parts_keep_their_samples_and_work_and_one_per_thread() {
        let big = 32 * 100_000_000; // 100 MFLOP a sample
                                    // 2 threads, 4 parts each: 32 samples in 8 parts of 4.
        assert_eq!(split_parts(32, 2, 4, big), 8);
        // 16 samples of 5 MFLOP: 4 parts of 4, not 8 of 2.
        assert_eq!(split_parts(16, 2, 4, 16 * 5_000_000), 4);
        // 16 samples of 100 MFLOP: 8 parts of 2; 8 of them, a part each.
        assert_eq!(split_parts(16, 2, 4, big / 2), 8);
        assert_eq!(split_parts(8, 2, 4, big / 4), 8);
        // 2 MFLOP a sample: parts of at least 10, so 3, rounded to 2 threads' 2.
        assert_eq!(split_parts(32, 2, 4, 32 * 2_000_000), 2);
        // 20 samples of 10 MFLOP on 2 threads: 5 parts of 4 round down to 4.
        assert_eq!(split_parts(20, 2, 4, 20 * 10_000_000), 4);
        // Of 100 MFLOP: 8 parts (of 3 and 2), 4 a thread.
        assert_eq!(split_parts(20, 2, 4, 20 * 100_000_000), 8);
        // Small batches still get a part per thread, never more than the samples.
        assert_eq!(split_parts(7, 2, 4, 7), 2);
        assert_eq!(split_parts(2, 2, 4, big), 2);
        assert_eq!(split_parts(1, 2, 4, big), 1);
        assert_eq!(split_parts(3, 4, 4, big), 3);
        // One per thread, as before the parts were shared out.
        assert_eq!(split_parts(32, 2, 1, big), 2);
        assert_eq!(split_parts(32, 2, 0, big), 2);
    }
}
