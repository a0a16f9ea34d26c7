#![warn(missing_docs)]
//! A model planned once on a backend for a batch size, then run many times.
//! Inputs of any sample count are fed in batches (the last one zero-padded).

use std::collections::BTreeMap;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::io::tensor::{shape_str, Tensor, TensorView};
use crate::model::Model;
use crate::ops::ValueId;
pub use crate::runtime::backend::Backend;
use crate::runtime::plan::Plan;

/// A model planned once on a backend for a batch size: buffers, kernels and
/// bind groups exist from here on, and every [`Session::predict`] reuses them.
///
/// # Example
///
/// ```
/// use std::collections::BTreeMap;
/// use vitped::{io::tensor::Tensor, Backend, Model, Session};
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
        let mut s = Self::assemble(&graph, batch, taps, |ids| {
            backend.plan_batch(&graph, &graph_for, batch, ids)
        })?;
        s.parts = s.plan.parts();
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
            if let Some(i) = crate::io::tensor::first_non_finite(t.data) {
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
