//! `y[i] = a[i] + b[i]` over `len` values (residual connections, the
//! detector's pyramid merges).

use super::{ReferenceOp, Values};
use crate::ops::Add;

/// `y[i] = a[i] + b[i]`.
pub fn add(a: &[f32], b: &[f32], y: &mut [f32]) {
    for i in 0..y.len() {
        y[i] = a[i] + b[i];
    }
}

impl ReferenceOp for Add {
    fn run_reference(&self, v: &Values, y: &mut [f32]) {
        let n = self.len;
        add(&v.get(self.a)[..n], &v.get(self.b)[..n], &mut y[..n]);
    }
}
