//! A graph is a model planned for one batch size: values (inputs, constants,
//! intermediates) and a fixed list of ops over them. Backends turn it into an
//! executable plan once and run that plan many times.

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::ops::{Need, Op, OpInfo, ValueId};

/// Where a value's data comes from.
#[derive(Clone, Debug)]
pub enum ValueKind {
    /// Written by the caller before each run.
    Input,
    /// Weights, uploaded once at plan time.
    Const(Arc<Vec<f32>>),
    /// Produced by an op.
    Temp,
}

/// One tensor of a graph.
#[derive(Clone, Debug)]
pub struct Value {
    /// Its name (tensor, input or intermediate).
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Input, constant or intermediate.
    pub kind: ValueKind,
}

impl Value {
    /// Elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// True without elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A model planned for one batch size.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    /// Every value.
    pub values: Vec<Value>,
    /// The ops, in execution order.
    pub ops: Vec<Op>,
    /// Inputs by name, in the order they were declared.
    pub inputs: Vec<(String, ValueId)>,
    /// Values a caller may read back: the final output and named taps.
    pub outputs: BTreeMap<String, ValueId>,
}

impl Graph {
    /// The error for `given` values written to value `id`, if it is not
    /// one of this graph's inputs or holds another number of values (what
    /// every CPU plan checks before it takes an input).
    ///
    /// # Errors
    /// [`Error::Plan`] for a value that is not an input, [`Error::Input`]
    /// naming it for a wrong length.
    pub fn check_input(&self, id: ValueId, given: usize) -> Result<()> {
        let Some(v) = self.values.get(id) else {
            return Err(Error::Plan(format!("value {id} is not an input")));
        };
        if !self.inputs.iter().any(|(_, i)| *i == id) {
            let name = &v.name;
            return Err(Error::Plan(format!(
                "value {id} (`{name}`) is not an input"
            )));
        }
        if v.len() != given {
            let why = format!("the plan holds {} values, {given} were given", v.len());
            return Err(Error::input(v.name.as_str(), why));
        }
        Ok(())
    }

    /// Zeros for every input `written` lacks: an input never written reads
    /// as zeros, as in a fresh plan.
    pub fn zero_unwritten_inputs(&self, written: &mut BTreeMap<ValueId, Vec<f32>>) {
        for (_, id) in &self.inputs {
            let len = self.values[*id].len();
            written.entry(*id).or_insert_with(|| vec![0.0; len]);
        }
    }

    /// Adds a value.
    pub fn add_value(
        &mut self,
        name: impl Into<String>,
        shape: Vec<usize>,
        kind: ValueKind,
    ) -> ValueId {
        self.values.push(Value {
            name: name.into(),
            shape,
            kind,
        });
        self.values.len() - 1
    }

    /// An input (the same id for a name declared twice).
    pub fn input(&mut self, name: &str, shape: Vec<usize>) -> ValueId {
        if let Some((_, id)) = self.inputs.iter().find(|(n, _)| n == name) {
            return *id;
        }
        let id = self.add_value(name, shape, ValueKind::Input);
        self.inputs.push((name.to_string(), id));
        id
    }

    /// A constant (weights).
    pub fn constant(
        &mut self,
        name: impl Into<String>,
        shape: Vec<usize>,
        data: Arc<Vec<f32>>,
    ) -> ValueId {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.add_value(name, shape, ValueKind::Const(data))
    }

    /// An intermediate.
    pub fn temp(&mut self, name: impl Into<String>, shape: Vec<usize>) -> ValueId {
        self.add_value(name, shape, ValueKind::Temp)
    }

    /// Appends an op after checking that every value it names exists and
    /// has the length the op needs; returns the op's output.
    pub fn push(&mut self, op: impl Into<Op>) -> Result<ValueId> {
        let op = op.into();
        op.check()
            .map_err(|why| Error::Plan(format!("op `{}`: {why}", op.name())))?;
        let (y, out_len) = op.output();
        let check = |id: ValueId, ok: &dyn Fn(usize) -> bool, need: usize, role: &str| {
            let Some(v) = self.values.get(id) else {
                return Err(Error::Plan(format!(
                    "op `{}` {role} value {id}, which the graph does not have",
                    op.name()
                )));
            };
            if ok(v.len()) {
                Ok(())
            } else {
                Err(Error::Plan(format!(
                    "op `{}` {role} `{}` {} ({} elements) but needs {need}",
                    op.name(),
                    v.name,
                    crate::io::tensor::shape_str(&v.shape),
                    v.len()
                )))
            }
        };
        for need in op.reads() {
            match need {
                Need::Exactly(id, n) => check(id, &|l| l == n, n, "reads")?,
                Need::AtLeast(id, n) => check(id, &|l| l >= n, n, "reads")?,
            }
        }
        check(y, &|l| l == out_len, out_len, "writes")?;
        if !matches!(self.values[y].kind, ValueKind::Temp) {
            return Err(Error::Plan(format!(
                "op `{}` writes `{}`, which is an input or a constant",
                op.name(),
                self.values[y].name
            )));
        }
        self.ops.push(op);
        Ok(y)
    }

    /// Names a value callers may read back.
    pub fn mark_output(&mut self, name: impl Into<String>, id: ValueId) {
        self.outputs.insert(name.into(), id);
    }

    /// FLOPs of every op.
    pub fn flops(&self) -> u64 {
        self.ops.iter().map(OpInfo::flops).sum()
    }

    /// Assigns every intermediate to a reusable slot: a slot is freed after
    /// the last op that reads its value, unless the value is in `keep`.
    /// An op's output never shares a slot with its inputs.
    pub fn allocate(&self, keep: &[ValueId]) -> Allocation {
        let mut last_use = vec![None::<usize>; self.values.len()];
        for (i, op) in self.ops.iter().enumerate() {
            for v in op.inputs() {
                last_use[v] = Some(i);
            }
        }
        let mut slot_of = vec![None; self.values.len()];
        let mut slot_len: Vec<usize> = Vec::new();
        let mut free: Vec<usize> = Vec::new();
        for (i, op) in self.ops.iter().enumerate() {
            let y = op.output_id();
            if slot_of[y].is_none() && matches!(self.values[y].kind, ValueKind::Temp) {
                let need = self.values[y].len();
                // Best fit: the smallest free slot that holds it, else grow
                // the largest; a kept value gets a slot of its own size,
                // since a free slot would lend it a larger earlier value's
                // length for good (MoveNet's 1.4 MB of heads held 4.5 MB).
                let reuse = !keep.contains(&y);
                let pick = free
                    .iter()
                    .enumerate()
                    .filter(|(_, s)| slot_len[**s] >= need)
                    .min_by_key(|(_, s)| slot_len[**s])
                    .or_else(|| free.iter().enumerate().max_by_key(|(_, s)| slot_len[**s]))
                    .map(|(fi, _)| fi)
                    .filter(|_| reuse);
                let slot = match pick {
                    Some(fi) => free.swap_remove(fi),
                    None => {
                        slot_len.push(0);
                        slot_len.len() - 1
                    }
                };
                slot_len[slot] = slot_len[slot].max(need);
                slot_of[y] = Some(slot);
            }
            for v in op.inputs() {
                if last_use[v] == Some(i) && !keep.contains(&v) {
                    if let Some(s) = slot_of[v] {
                        if !free.contains(&s) {
                            free.push(s);
                        }
                    }
                }
            }
            // An output nobody reads is dead at once (unless kept).
            if last_use[y].is_none() && !keep.contains(&y) {
                if let Some(s) = slot_of[y] {
                    free.push(s);
                }
            }
        }
        Allocation { slot_of, slot_len }
    }
}

impl Graph {
    /// Refuses a plan whose inputs and intermediate slots need more than
    /// `limits::MAX_PLAN_BYTES`, before anything is allocated.
    pub fn check_plan_size(&self, alloc: &Allocation) -> Result<()> {
        let inputs = self
            .inputs
            .iter()
            .map(|&(_, id)| self.values[id].len() as u64);
        let slots = alloc.slot_len.iter().map(|&n| n as u64);
        let bytes = inputs
            .chain(slots)
            .fold(0u64, |a, n| a.saturating_add(n.saturating_mul(4)));
        let max = crate::io::limits::MAX_PLAN_BYTES;
        if bytes > max {
            return Err(Error::Capacity {
                what: "the plan's inputs and intermediates".into(),
                needs_mib: bytes >> 20,
                limit: "the plan size limit of docs/LIMITS.md".into(),
                limit_mib: max >> 20,
                hint: "use a smaller batch".into(),
            });
        }
        Ok(())
    }
}

/// Where every intermediate lives.
#[derive(Clone, Debug)]
pub struct Allocation {
    /// The slot of each intermediate value (None for inputs and constants).
    pub slot_of: Vec<Option<usize>>,
    /// Length in f32 of each slot.
    pub slot_len: Vec<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::{Activation, Linear};

    /// `x [1, k] → y [1, n]`, a linear layer without bias.
    fn linear(g: &mut Graph, x: ValueId, k: usize, n: usize, name: &str) -> ValueId {
        let w = g.constant(format!("{name}.w"), vec![n, k], Arc::new(vec![0.0; n * k]));
        let y = g.temp(name, vec![1, n]);
        g.push(Linear {
            x,
            w,
            bias: None,
            y,
            m: 1,
            k,
            n,
            act: Activation::None,
            residual: None,
            norm: None,
        })
        .unwrap()
    }

    #[test]
    fn a_kept_value_gets_a_slot_of_its_own_size() {
        // x → a (1000) → b (10) → d (10): a's slot is free when d is made.
        let mut g = Graph::default();
        let x = g.input("x", vec![1, 4]);
        let a = linear(&mut g, x, 4, 1000, "a");
        let b = linear(&mut g, a, 1000, 10, "b");
        let d = linear(&mut g, b, 10, 10, "d");
        // Not kept, d reuses a's slot; kept, it has one of its own length.
        let loose = g.allocate(&[]);
        assert_eq!(loose.slot_of[d], loose.slot_of[a]);
        let kept = g.allocate(&[d]);
        let slot = kept.slot_of[d].unwrap();
        assert_eq!(kept.slot_len[slot], 10);
        assert_ne!(kept.slot_of[d], kept.slot_of[a]);
    }
}
