//! Lowering, a pure step: a graph and a [`Target`] in, the launches of every
//! op out, with the kernel each op runs: no device is touched, so the choice
//! is testable (and printable) without one. `plan` turns launches into
//! buffers, bind groups and pipelines.

use std::collections::{HashMap, HashSet};

use super::kernel::{Binding, Launch, Target};
use super::kernels;
use crate::error::{Error, Result};
use crate::graph::{Graph, ValueKind};
use crate::ops::{OpInfo, ValueId};

/// Every op's launches, in order.
#[derive(Debug)]
pub struct Lowered {
    /// The launches of all ops, in dispatch order.
    pub launches: Vec<Launch>,
    /// The op (index in `Graph::ops`) of each launch.
    pub op_of: Vec<usize>,
    /// Constants stored as f16 (read only through `load_w`).
    pub f16: HashSet<ValueId>,
    /// Each launch's buffers in `@binding` order (1, 2, ...), matched by name.
    pub bound: Vec<Vec<(u32, Binding)>>,
}

impl Lowered {
    /// The kernels each op runs, in op order.
    pub fn kernels(&self, ops: usize) -> Vec<Vec<&'static str>> {
        Self::kernels_of(&self.launches, &self.op_of, ops)
    }

    /// As [`Lowered::kernels`], over launches taken apart.
    pub fn kernels_of(launches: &[Launch], op_of: &[usize], ops: usize) -> Vec<Vec<&'static str>> {
        let mut out = vec![Vec::new(); ops];
        for (l, &op) in launches.iter().zip(op_of) {
            out[op].push(l.kernel.name);
        }
        out
    }
}

/// Lowers `graph` for `target`; with `f16_weights`, the constants only ever
/// read as a linear layer's weight are marked for f16 storage (`W_F16`).
///
/// # Errors
/// [`Error::Plan`] where an op has no kernel for the target, or needs more
/// workgroups than a dispatch dimension allows, or f16 arithmetic is asked
/// of a device without `SHADER_F16`.
pub fn lower(
    graph: &Graph,
    reads: &[ValueId],
    target: &Target,
    f16_weights: bool,
) -> Result<Lowered> {
    if target.f16_arithmetic && !target.shader_f16 {
        return Err(Error::Plan(
            "f16 arithmetic needs an adapter with SHADER_F16 (`vitped info` lists it as \"f16\"); \
             leave PlanOptions::f16_arithmetic off here"
                .into(),
        ));
    }
    let mut launches = Vec::new();
    let mut op_of = Vec::new();
    for (i, op) in graph.ops.iter().enumerate() {
        for l in kernels::launches(op, target)? {
            let max = target.max_workgroups_per_dim;
            if l.groups.iter().any(|&g| g > max) {
                return Err(Error::Plan(format!(
                    "op `{}` needs {:?} workgroups of kernel `{}`, over this adapter's {max} per dimension",
                    op.name(),
                    l.groups,
                    l.kernel.name
                )));
            }
            launches.push(l);
            op_of.push(i);
        }
    }
    let bound = launches
        .iter()
        .map(|l| bind_by_name(graph, l))
        .collect::<Result<Vec<_>>>()?;
    let f16 = if f16_weights {
        f16_constants(graph, reads, &launches)
    } else {
        HashSet::new()
    };
    for l in &mut launches {
        if l.f16_weight.is_some_and(|w| f16.contains(&w)) {
            l.constants.push(("W_F16", 1.0));
        }
    }
    Ok(Lowered {
        launches,
        op_of,
        f16,
        bound,
    })
}

/// The constants that may be stored as f16: bound only where a launch
/// reads them through `load_w` ([`Launch::f16_weight`]), never read back.
fn f16_constants(graph: &Graph, reads: &[ValueId], launches: &[Launch]) -> HashSet<ValueId> {
    let mut ok: HashMap<ValueId, bool> = HashMap::new();
    for l in launches {
        for (_, b) in &l.bindings {
            if let Binding::Value(v) = *b {
                *ok.entry(v).or_insert(true) &= l.f16_weight == Some(v);
            }
        }
    }
    ok.into_iter()
        .filter(|&(v, fine)| {
            fine && !reads.contains(&v) && matches!(graph.values[v].kind, ValueKind::Const(_))
        })
        .map(|(v, _)| v)
        .collect()
}

/// `launch`'s buffers in binding order: each storage variable its kernel
/// declares bound exactly once, by name, and the writable ones to an
/// intermediate or scratch, never to an input, a constant or the zeros.
///
/// # Errors
/// [`Error::Plan`] naming the kernel and the variable that is missing,
/// unknown, bound twice or bound read-only data for writing.
pub fn bind_by_name(graph: &Graph, launch: &Launch) -> Result<Vec<(u32, Binding)>> {
    let kernel = launch.kernel.name;
    let declared = launch.kernel.declared()?;
    let bad = |why: String| Error::Plan(format!("kernel `{kernel}`: {why}"));
    for (name, _) in &launch.bindings {
        let n = launch.bindings.iter().filter(|(m, _)| m == name).count();
        if n > 1 {
            return Err(bad(format!("`{name}` is bound {n} times")));
        }
        if !declared.iter().any(|d| !d.uniform && d.name == *name) {
            let known: Vec<&str> = declared
                .iter()
                .filter(|d| !d.uniform)
                .map(|d| d.name.as_str())
                .collect();
            return Err(bad(format!(
                "binds `{name}`, which it does not declare (it declares {})",
                known.join(", ")
            )));
        }
    }
    let mut out = Vec::new();
    for d in declared.iter().filter(|d| !d.uniform) {
        let Some(&(_, b)) = launch.bindings.iter().find(|(n, _)| *n == d.name) else {
            return Err(bad(format!(
                "`{}` (@binding({})) is not bound",
                d.name, d.binding
            )));
        };
        let writable_ok = match b {
            Binding::Value(id) => {
                matches!(graph.values.get(id).map(|v| &v.kind), Some(ValueKind::Temp))
            }
            Binding::Scratch(_) => true,
            Binding::Zeros => false,
        };
        if !d.read_only && !writable_ok {
            return Err(bad(format!(
                "`{}` is written, but is bound to {b:?}, which is not an intermediate",
                d.name
            )));
        }
        out.push((d.binding, b));
    }
    Ok(out)
}
