//! Where a graph builder gets its tensors: a loaded file (every request is
//! checked against the shape the config implies) or seeded random init.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::io::tensor::{shape_str, Tensor};
use crate::rng::Rng;

/// What a parameter is, so random init can follow PyTorch's defaults.
#[derive(Clone, Copy, Debug)]
pub enum Param {
    /// Linear / Conv3d / LSTM weights and biases: U(-1/√fan_in, 1/√fan_in).
    Uniform {
        /// Inputs per output: the bound is 1/√fan_in.
        fan_in: usize,
    },
    /// Ones.
    NormWeight,
    /// Zeros.
    NormBias,
    /// CLS tokens and learned positions: N(0, 0.02²).
    Embedding,
}

/// Where a graph builder takes its tensors from: a file or random init.
pub trait WeightSource {
    /// The tensor `name` of `shape` (made with `kind` where random).
    ///
    /// # Errors
    /// [`Error::Tensor`] for a missing, mis-shaped or non-finite tensor.
    fn get(&self, name: &str, shape: &[usize], kind: Param) -> Result<Arc<Vec<f32>>>;
}

/// Tensors from a file. Tracks which were used, so unexpected ones are reported.
pub struct Weights {
    tensors: BTreeMap<String, (Vec<usize>, Arc<Vec<f32>>)>,
    // A mutex, not a RefCell: a loaded model is shared between threads
    // (the Python package's `Model`).
    used: std::sync::Mutex<BTreeSet<String>>,
}

impl Clone for Weights {
    fn clone(&self) -> Self {
        let used = self.used.lock().unwrap_or_else(|e| e.into_inner()).clone();
        Weights {
            tensors: self.tensors.clone(),
            used: std::sync::Mutex::new(used),
        }
    }
}

impl Weights {
    /// The tensors of a file.
    pub fn new(tensors: BTreeMap<String, Tensor>) -> Self {
        Weights {
            tensors: tensors
                .into_iter()
                .map(|(n, t)| (n, (t.shape, Arc::new(t.data))))
                .collect(),
            used: std::sync::Mutex::new(BTreeSet::new()),
        }
    }

    /// The tensors no graph asked for.
    pub fn unused(&self) -> Vec<String> {
        let used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        self.tensors
            .keys()
            .filter(|k| !used.contains(*k))
            .cloned()
            .collect()
    }

    /// Names and shapes.
    pub fn iter(&self) -> impl Iterator<Item = (&String, &Vec<usize>)> {
        self.tensors.iter().map(|(n, (s, _))| (n, s))
    }
}

impl WeightSource for Weights {
    fn get(&self, name: &str, shape: &[usize], _: Param) -> Result<Arc<Vec<f32>>> {
        let Some((found, data)) = self.tensors.get(name) else {
            return Err(Error::tensor(
                name,
                format!("missing (expected shape {})", shape_str(shape)),
            ));
        };
        if found != shape {
            return Err(Error::tensor(
                name,
                format!(
                    "expected shape {}, found {}",
                    shape_str(shape),
                    shape_str(found)
                ),
            ));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::tensor(
                name,
                format!(
                    "holds a non-finite value ({}) at flat index {i}: the model would give NaN",
                    data[i]
                ),
            ));
        }
        self.used
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(name.to_string());
        Ok(data.clone())
    }
}

/// Seeded random parameters, PyTorch-like; remembers what it made.
pub struct RandomInit {
    rng: RefCell<Rng>,
    made: RefCell<BTreeMap<String, Tensor>>,
    count: RefCell<u64>,
}

impl RandomInit {
    /// Seeded random parameters.
    pub fn new(seed: u64) -> Self {
        RandomInit {
            rng: RefCell::new(Rng::new(seed)),
            made: RefCell::new(BTreeMap::new()),
            count: RefCell::new(0),
        }
    }

    /// Everything made so far.
    pub fn into_tensors(self) -> BTreeMap<String, Tensor> {
        self.made.into_inner()
    }
}

impl WeightSource for RandomInit {
    fn get(&self, name: &str, shape: &[usize], kind: Param) -> Result<Arc<Vec<f32>>> {
        if let Some(t) = self.made.borrow().get(name) {
            return Ok(Arc::new(t.data.clone()));
        }
        let n: usize = shape.iter().product();
        let total = *self.count.borrow() + n as u64;
        if total > crate::io::limits::MAX_PARAMETERS {
            return Err(Error::Config(format!(
                "the model needs more than {} parameters (at `{name}`), over the limit (docs/LIMITS.md)",
                crate::io::limits::MAX_PARAMETERS
            )));
        }
        *self.count.borrow_mut() = total;
        let mut rng = self.rng.borrow_mut();
        let data: Vec<f32> = match kind {
            Param::Uniform { fan_in } => rng.vec_uniform(n, 1.0 / (fan_in.max(1) as f32).sqrt()),
            Param::NormWeight => vec![1.0; n],
            Param::NormBias => vec![0.0; n],
            Param::Embedding => (0..n)
                .map(|_| 0.02 * rng.normal().clamp(-2.0, 2.0))
                .collect(),
        };
        self.made
            .borrow_mut()
            .insert(name.to_string(), Tensor::new(shape.to_vec(), data.clone()));
        Ok(Arc::new(data))
    }
}
