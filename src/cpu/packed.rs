//! Packed forms of constant weights, shared by every CPU plan made from the
//! same constant: the pose estimator plans a session per crop count over
//! one set of folded weights (`model::cnn::Folded`), and each would
//! otherwise hold its own copy of every panel. A form is known by its
//! constant (the same `Arc`, alive) and how it was packed; it lives while a
//! plan holds it.

use std::sync::{Arc, Mutex, Weak};

use super::{gemm, winograd};

/// How a constant was packed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Form {
    /// `gemm::pack` of an `[n, k]` weight for `isa`'s tile.
    Panels(gemm::Isa, usize, usize),
    /// `winograd::transform_weight` with this tiling, for `isa`.
    Winograd(winograd::Tiling, gemm::Isa),
}

struct Entry {
    constant: Weak<Vec<f32>>,
    form: Form,
    packed: Weak<Vec<f32>>,
}

static SHARED: Mutex<Vec<Entry>> = Mutex::new(Vec::new());

/// `constant` packed as `form`: the copy another live plan already holds,
/// else `pack()`'s, kept for the next plan.
pub fn shared(
    constant: &Arc<Vec<f32>>,
    form: Form,
    pack: impl FnOnce() -> Vec<f32>,
) -> Arc<Vec<f32>> {
    let Ok(mut entries) = SHARED.lock() else {
        return Arc::new(pack());
    };
    // Entries whose constant or packing is gone are dropped first, so an
    // address reused by a new constant never finds an old packing.
    entries.retain(|e| e.constant.strong_count() > 0 && e.packed.strong_count() > 0);
    let found = entries.iter().find(|e| {
        e.form == form
            && e.constant
                .upgrade()
                .is_some_and(|c| Arc::ptr_eq(&c, constant))
    });
    if let Some(p) = found.and_then(|e| e.packed.upgrade()) {
        return p;
    }
    let packed = Arc::new(pack());
    entries.push(Entry {
        constant: Arc::downgrade(constant),
        form,
        packed: Arc::downgrade(&packed),
    });
    packed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_constant_packed_one_way_is_packed_once_while_held() {
        let c = Arc::new(vec![1.0f32; 64]);
        let form = Form::Panels(gemm::Isa::for_width(8), 8, 8);
        let mut packs = 0;
        let a = shared(&c, form, || {
            packs += 1;
            vec![2.0; 64]
        });
        let b = shared(&c, form, || unreachable!("packed again"));
        assert!(Arc::ptr_eq(&a, &b) && packs == 1);
        // Another constant with the same values is another entry.
        let d = Arc::new(vec![1.0f32; 64]);
        let e = shared(&d, form, || vec![3.0; 64]);
        assert_eq!(e[0], 3.0);
        // Once no plan holds the packing, it is made again.
        drop((a, b));
        let again = shared(&c, form, || vec![4.0; 64]);
        assert_eq!(again[0], 4.0);
    }
}
