#![warn(missing_docs)]
//! A model planned once on a backend for a batch size, then run many times.
//! Inputs of any sample count are fed in batches (the last one zero-padded).

use std::collections::BTreeMap;
use std::time::Instant;

pub use crate::backend::Backend;
use crate::cpu::split::SplitPlan;
use crate::error::{Error, Result};
use crate::model::Model;
use crate::ops::ValueId;
use crate::plan::Plan;
use crate::tensor::{shape_str, Tensor, TensorView};

/// A model planned once on a backend for a batch size: buffers, kernels and
/// bind groups exist from here on, and every [`Session::predict`] reuses them.
///
/// # Example
///
/// ```
/// use std::collections::BTreeMap;
/// use vitped::{tensor::Tensor, Backend, Model, Session};
///
/// let model = Model::load("weights/bbox-only-jaad_all.safetensors".as_ref())?;
/// let mut session = Session::new(&model, &Backend::cpu(), 4, &["streams.bbox.pooled"])?;
/// // Ten windows of 15 box deltas: fed as batches of 4, the last one padded.
/// let inputs = BTreeMap::from([("bbox".to_string(), Tensor::zeros(vec![10, 15, 4]))]);
/// let out = session.predict(&inputs)?;
/// assert_eq!(out.probability.len(), 10);
/// assert_eq!(out.taps["streams.bbox.pooled"].shape, [10, 32]);
/// # Ok::<(), vitped::Error>(())
/// ```
pub struct Session {
    plan: Box<dyn Plan>,
    batch: usize,
    /// (name, value, shape without batch) of every input.
    inputs: Vec<(String, ValueId, Vec<usize>)>,
    /// Values read back each run: `probability` first, then the taps.
    reads: Vec<(String, ValueId)>,
    /// Seconds the device spent in kernels during the last run (GPU with timestamps).
    pub last_kernel_seconds: Option<f64>,
    /// Parts the batch is cut into, each run on its own thread (CPU; 1: whole).
    parts: usize,
    /// Wall-clock seconds of the whole last `predict`: the input checks, the
    /// copies in, the runs and the copies out.
    pub last_wall_seconds: f64,
}

/// What a prediction gives back: per read value, all samples concatenated.
#[derive(Clone, Debug)]
pub struct Prediction {
    /// The crossing probability of every sample, `[samples]`.
    pub probability: Vec<f32>,
    /// Requested intermediates, `[samples, ...]`.
    pub taps: BTreeMap<String, Tensor>,
}

/// Samples a part holds at least when there are more parts than threads,
/// and work: below it, each op's fixed cost (tens of microseconds for a
/// hand-off and a small GEMM's set-up, times some 25 ops) costs more than
/// the balance wins (bbox-only at batch 32, 2.1 MFLOP a sample, ran 9,700
/// clips/s as 2 parts and 6,700 as 8 on 2 cores).
const MIN_PART_SAMPLES: usize = 4;
const MIN_PART_FLOPS: u64 = 20_000_000;

/// How many parts a CPU batch is cut into: `per_thread` per thread while
/// each keeps [`MIN_PART_SAMPLES`] and [`MIN_PART_FLOPS`] (`flops` is the
/// whole batch's), a multiple of the threads so that idle threads finish
/// together, never fewer than one per thread, never more than the samples.
fn split_parts(batch: usize, threads: usize, per_thread: usize, flops: u64) -> usize {
    let per_sample = (flops / batch.max(1) as u64).max(1);
    let min_samples = MIN_PART_FLOPS.div_ceil(per_sample) as usize;
    let fit = batch / min_samples.max(MIN_PART_SAMPLES);
    let parts = (threads * per_thread.max(1)).min(fit);
    if parts <= threads {
        return threads.min(batch);
    }
    parts / threads * threads
}

impl Session {
    /// Plans `model` for `batch` samples per run; `taps` names intermediates
    /// to read back (see `vitped inspect` or `Graph::outputs` for the names).
    ///
    /// # Errors
    /// [`Error::Plan`] for an unknown tap (listing the known ones), a batch over
    /// the limits, or a plan the device cannot hold; [`Error::Gpu`] when a
    /// kernel does not compile.
    pub fn new(model: &Model, backend: &Backend, batch: usize, taps: &[&str]) -> Result<Self> {
        Self::from_builder(|b| model.graph(b), backend, batch, taps)
    }

    /// A session over the graphs `graph_for` builds (for `batch`, and on a
    /// CPU backend that cuts batches, for each part's sample count: e.g.
    /// [`Model::graph_from_slices`]); they must have a `probability` output.
    ///
    /// # Errors
    /// As [`Session::new`], and `graph_for`'s.
    pub fn from_builder(
        graph_for: impl Fn(usize) -> Result<crate::graph::Graph>,
        backend: &Backend,
        batch: usize,
        taps: &[&str],
    ) -> Result<Self> {
        let graph = graph_for(batch)?;
        let resolved = backend.resolved();
        let threads = rayon::current_num_threads();
        let parts = split_parts(batch, threads, resolved.cpu_parts_per_thread, graph.flops());
        let split = !backend.is_gpu() && resolved.cpu_split && parts >= 2;
        if !split {
            return Self::assemble(&graph, batch, taps, |ids| backend.plan(&graph, ids));
        }
        // Equal parts, the first ones one sample larger where it does not divide.
        let sizes = (0..parts).map(|i| batch / parts + usize::from(i < batch % parts));
        let graphs = sizes
            .map(|b| Ok((backend.rewrite(&graph_for(b)?).into_owned(), b)))
            .collect::<Result<Vec<_>>>()?;
        let mut cut = 1;
        let mut s = Self::assemble(&graph, batch, taps, |ids| {
            match SplitPlan::new(&graph, graphs, ids, &resolved)? {
                Some(p) => {
                    cut = p.parts();
                    backend.report(&backend.rewrite(&graph), p.kernels());
                    Ok(Box::new(p))
                }
                None => backend.plan(&graph, ids),
            }
        })?;
        s.parts = cut;
        Ok(s)
    }

    /// A session over one graph built for `batch`, planned whole (a CPU
    /// batch is not cut: use [`Session::from_builder`] for that).
    ///
    /// # Errors
    /// As [`Session::new`].
    pub fn from_graph(
        graph: &crate::graph::Graph,
        backend: &Backend,
        batch: usize,
        taps: &[&str],
    ) -> Result<Self> {
        Self::assemble(graph, batch, taps, |ids| backend.plan(graph, ids))
    }

    /// The session over `graph` with the plan `make` gives for the read ids.
    fn assemble(
        graph: &crate::graph::Graph,
        batch: usize,
        taps: &[&str],
        make: impl FnOnce(&[ValueId]) -> Result<Box<dyn Plan>>,
    ) -> Result<Self> {
        let Some(&prob) = graph.outputs.get("probability") else {
            return Err(Error::Plan("the graph has no `probability` output".into()));
        };
        let mut reads = vec![("probability".to_string(), prob)];
        for &t in taps {
            let Some(&id) = graph.outputs.get(t) else {
                let known: Vec<&str> = graph.outputs.keys().map(String::as_str).collect();
                return Err(Error::Plan(format!(
                    "no intermediate named `{t}`; known: {}",
                    known.join(", ")
                )));
            };
            reads.push((t.to_string(), id));
        }
        let ids: Vec<ValueId> = reads.iter().map(|r| r.1).collect();
        let inputs = graph
            .inputs
            .iter()
            .map(|(n, id)| (n.clone(), *id, graph.values[*id].shape[1..].to_vec()))
            .collect();
        let plan = make(&ids)?;
        Ok(Session {
            plan,
            batch,
            inputs,
            reads,
            last_kernel_seconds: None,
            parts: 1,
            last_wall_seconds: 0.0,
        })
    }

    /// The names of the model's inputs, in the graph's order.
    pub fn input_names(&self) -> Vec<String> {
        self.inputs.iter().map(|i| i.0.clone()).collect()
    }

    /// Samples per run.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Compute dispatches per batch on a GPU (one queue submission holds
    /// them all); None on the CPU.
    pub fn dispatches(&self) -> Option<usize> {
        self.plan.dispatches()
    }

    /// How many parts a run cuts the batch into, each planned whole and
    /// taken by whichever thread is free (the CPU backend, batches of two or
    /// more: `cpu::split`); 1 when the batch runs as one plan.
    pub fn parts(&self) -> usize {
        self.parts
    }

    /// Checks the inputs: every one present, shapes `[N, ...]` with one N, finite values.
    fn check(&self, inputs: &BTreeMap<String, TensorView>) -> Result<usize> {
        let mut samples = None;
        for (name, _, shape) in &self.inputs {
            let Some(t) = inputs.get(name) else {
                return Err(Error::input(
                    name,
                    format!(
                        "missing (expected shape [N, {}])",
                        shape_str(shape).trim_matches(|c| c == '[' || c == ']')
                    ),
                ));
            };
            if t.shape.len() != shape.len() + 1 || t.shape[1..] != shape[..] {
                return Err(Error::input(
                    name,
                    format!(
                        "expected shape [N, {}], found {}",
                        shape_str(shape).trim_matches(|c| c == '[' || c == ']'),
                        shape_str(t.shape)
                    ),
                ));
            }
            match samples {
                None => samples = Some(t.shape[0]),
                Some(n) if n != t.shape[0] => {
                    return Err(Error::input(
                        name,
                        format!("has {} samples, other inputs have {n}", t.shape[0]),
                    ));
                }
                _ => {}
            }
            if let Some(i) = crate::tensor::first_non_finite(t.data) {
                let per = (t.data.len() / t.shape[0].max(1)).max(1);
                return Err(Error::Sample {
                    sample: i / per,
                    reason: format!(
                        "input `{name}` holds a non-finite value ({}) at index {} of the sample",
                        t.data[i],
                        i % per
                    ),
                });
            }
        }
        let n = samples.unwrap_or(0);
        if n == 0 {
            return Err(Error::NoSamples);
        }
        Ok(n)
    }

    /// Runs every sample, `batch` at a time.
    ///
    /// # Errors
    /// [`Error::Input`] for a missing input or a wrong shape (naming the input
    /// and both shapes), [`Error::Sample`] for a non-finite input value or a
    /// non-finite probability (naming the sample), [`Error::NoSamples`], and
    /// the backend's errors ([`Error::Gpu`] on a device failure).
    pub fn predict(&mut self, inputs: &BTreeMap<String, Tensor>) -> Result<Prediction> {
        let views = inputs.iter().map(|(k, t)| (k.clone(), t.view())).collect();
        self.predict_views(&views)
    }

    /// [`Session::predict`] on borrowed inputs (the bindings' arrays), read
    /// without a copy: full batches are handed to the plan in place.
    ///
    /// # Errors
    /// As [`Session::predict`].
    pub fn predict_views(&mut self, inputs: &BTreeMap<String, TensorView>) -> Result<Prediction> {
        let t0 = Instant::now();
        let n = self.check(inputs)?;
        let mut outs: Vec<Vec<f32>> = vec![Vec::new(); self.reads.len()];
        let mut start = 0;
        let mut kernel = None::<f64>;
        while start < n {
            let take = self.batch.min(n - start);
            // Full batches are handed over in place (the CPU plans read
            // them without a copy); the last, short one is zero-padded.
            let padded: Vec<Vec<f32>>;
            let mut given: Vec<(ValueId, &[f32])> = Vec::with_capacity(self.inputs.len());
            if take == self.batch {
                for (name, id, shape) in &self.inputs {
                    let per: usize = shape.iter().product();
                    given.push((*id, &inputs[name].data[start * per..(start + take) * per]));
                }
            } else {
                padded = self
                    .inputs
                    .iter()
                    .map(|(name, _, shape)| {
                        let per: usize = shape.iter().product();
                        let mut chunk = vec![0.0; self.batch * per];
                        chunk[..take * per]
                            .copy_from_slice(&inputs[name].data[start * per..(start + take) * per]);
                        chunk
                    })
                    .collect();
                given.extend(
                    self.inputs
                        .iter()
                        .zip(&padded)
                        .map(|((_, id, _), d)| (*id, &d[..])),
                );
            }
            let stats = self.plan.run_with(&given)?;
            if let Some(k) = stats.kernel_seconds {
                *kernel.get_or_insert(0.0) += k;
            }
            for (o, (_, id)) in outs.iter_mut().zip(&self.reads) {
                let v = self.plan.read(*id)?;
                let per = v.len() / self.batch;
                o.extend_from_slice(&v[..take * per]);
            }
            start += take;
        }
        self.last_wall_seconds = t0.elapsed().as_secs_f64();
        self.last_kernel_seconds = kernel;
        let mut outs = outs.into_iter();
        let probability = outs.next().unwrap_or_default();
        if let Some(i) = probability.iter().position(|p| !p.is_finite()) {
            return Err(Error::Sample {
                sample: i,
                reason: format!(
                    "the model gives a non-finite probability ({}): the inputs are too large \
                     for f32 arithmetic",
                    probability[i]
                ),
            });
        }
        let taps = self.reads[1..]
            .iter()
            .zip(outs)
            .map(|((name, _), data)| {
                let per = data.len() / n;
                (name.clone(), Tensor::new(vec![n, per], data))
            })
            .collect();
        Ok(Prediction { probability, taps })
    }
}

#[cfg(test)]
mod tests {
    use super::split_parts;

    #[test]
    fn parts_keep_their_samples_and_work_and_one_per_thread() {
        let big = 32 * 100_000_000; // 100 MFLOP a sample
                                    // 2 threads, 4 parts each: 32 samples in 8 parts of 4.
        assert_eq!(split_parts(32, 2, 4, big), 8);
        // 16 samples: 4 parts of 4, not 8 of 2.
        assert_eq!(split_parts(16, 2, 4, big / 2), 4);
        // 2 MFLOP a sample: parts of at least 10, so 3, rounded to 2 threads' 2.
        assert_eq!(split_parts(32, 2, 4, 32 * 2_000_000), 2);
        // 20 samples of 100 MFLOP on 2 threads: 5 parts of 4 round down to 4.
        assert_eq!(split_parts(20, 2, 4, 20 * 100_000_000), 4);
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
