#![warn(missing_docs)]
//! A plain host tensor: a shape and row-major f32 data.

use crate::error::{Error, Result};

/// A shape and its row-major f32 data; `data.len()` is the product of `shape`.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// Sizes of the axes, outermost first (the batch axis for inputs).
    pub shape: Vec<usize>,
    /// The elements, last axis fastest.
    pub data: Vec<f32>,
}

/// A borrowed tensor: a shape and row-major data someone else owns (a
/// NumPy array, a C caller's buffer), read without a copy.
#[derive(Clone, Copy, Debug)]
pub struct TensorView<'a> {
    /// Sizes of the axes, outermost first.
    pub shape: &'a [usize],
    /// The elements, last axis fastest; as long as the product of `shape`.
    pub data: &'a [f32],
}

impl<'a> TensorView<'a> {
    /// A view of `data` as `shape`.
    ///
    /// # Errors
    /// [`Error::Input`] naming `name` when the lengths disagree.
    pub fn new(name: &str, shape: &'a [usize], data: &'a [f32]) -> Result<Self> {
        let want = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if want != Some(data.len()) {
            return Err(Error::input(
                name,
                format!(
                    "{} values given for shape {shape:?}, which holds {}",
                    data.len(),
                    want.map_or("more than usize::MAX".to_string(), |n| n.to_string())
                ),
            ));
        }
        Ok(TensorView { shape, data })
    }
}

impl Tensor {
    /// This tensor, borrowed.
    pub fn view(&self) -> TensorView<'_> {
        TensorView {
            shape: &self.shape,
            data: &self.data,
        }
    }

    /// A tensor of `shape` holding `data`.
    ///
    /// # Panics
    /// When `data.len()` is not the product of `shape` (a caller's bug; file
    /// readers check sizes before they get here).
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "tensor data does not match its shape {shape:?}"
        );
        Tensor { shape, data }
    }

    /// A tensor of `shape` filled with zeros.
    pub fn zeros(shape: Vec<usize>) -> Self {
        let n = shape.iter().product();
        Tensor {
            shape,
            data: vec![0.0; n],
        }
    }

    /// Rows `start..end` of the first axis, as a new tensor `[end - start, ...]`.
    pub fn rows(&self, start: usize, end: usize) -> Tensor {
        let row: usize = self.shape[1..].iter().product();
        let mut shape = self.shape.clone();
        shape[0] = end - start;
        Tensor::new(shape, self.data[start * row..end * row].to_vec())
    }

    /// The number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True when the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Checks the shape.
    ///
    /// # Errors
    /// [`Error::Tensor`] naming `name`, the expected and the found shape.
    pub fn expect_shape(&self, name: &str, shape: &[usize]) -> Result<()> {
        if self.shape != shape {
            return Err(Error::tensor(
                name,
                format!("expected shape {shape:?}, found {:?}", self.shape),
            ));
        }
        Ok(())
    }
}

/// `[2, 3]` for a shape, as messages print it.
pub fn shape_str(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

/// Values per block of [`first_non_finite`]: one bitwise pass the compiler
/// vectorises, rayon's hand-off only where a value has many blocks.
const FINITE_BLOCK: usize = 1 << 14;

/// The index of the first NaN or ±Inf in `data`, if any. Every input of a
/// prediction goes through it, so it is a vectorised pass over blocks
/// (exponent bits all ones), in parallel for large inputs, and looks for
/// the exact position only in a block that failed.
pub fn first_non_finite(data: &[f32]) -> Option<usize> {
    use rayon::prelude::*;
    fn block_ok(b: &[f32]) -> bool {
        b.iter().fold(0u32, |bad, v| {
            bad | u32::from(v.to_bits() & 0x7f80_0000 == 0x7f80_0000)
        }) == 0
    }
    let bad_block = if data.len() >= 8 * FINITE_BLOCK {
        data.par_chunks(FINITE_BLOCK)
            .position_first(|b| !block_ok(b))
    } else {
        data.chunks(FINITE_BLOCK).position(|b| !block_ok(b))
    }?;
    let start = bad_block * FINITE_BLOCK;
    data[start..]
        .iter()
        .position(|v| !v.is_finite())
        .map(|i| start + i)
}

#[cfg(test)]
mod tests {
    use super::{first_non_finite, FINITE_BLOCK};

    #[test]
    fn first_non_finite_finds_the_first_bad_value() {
        let n = 9 * FINITE_BLOCK + 5; // the parallel path, a short last block
        let mut v = vec![1.0f32; n];
        v[7] = f32::MAX;
        v[8] = f32::MIN_POSITIVE / 2.0; // subnormal: finite
        assert_eq!(first_non_finite(&v), None);
        for (at, bad) in [
            (n - 1, f32::NAN),
            (3 * FINITE_BLOCK + 2, f32::INFINITY),
            (0, f32::NEG_INFINITY),
        ] {
            v[at] = bad;
            assert_eq!(first_non_finite(&v), Some(at), "{bad} at {at}");
        }
        assert_eq!(first_non_finite(&v[1..100]), None);
        assert_eq!(first_non_finite(&[2.0, f32::NAN, f32::NAN]), Some(1));
        assert_eq!(first_non_finite(&[]), None);
    }
}
