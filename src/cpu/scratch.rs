//! Each thread's scratch buffers, lent to the CPU plans that run on it for
//! the length of one run ([`super::CpuPlan`]): plans that run one after
//! another share the memory of their intermediates, so a thread holds the
//! largest plan's and not every plan's. A buffer is taken best-fit and
//! grown only where none is large enough; contents are not cleared (every
//! op writes its whole output, as slot reuse inside a plan already needs).

use std::cell::RefCell;

/// Buffers a thread keeps at most; past it the smallest is freed.
const MAX_BUFFERS: usize = 64;

thread_local! {
    static POOL: RefCell<Vec<Vec<f32>>> = const { RefCell::new(Vec::new()) };
}

/// A buffer of at least `len` values (the caller slices it): the smallest
/// kept one that holds it, else the largest grown, else a new one. A kept
/// buffer keeps its length, so a run zeroes nothing it had before.
pub fn take(len: usize) -> Vec<f32> {
    POOL.with(|p| {
        let mut pool = p.borrow_mut();
        let fits = (0..pool.len())
            .filter(|&i| pool[i].len() >= len)
            .min_by_key(|&i| pool[i].len());
        let pick = fits.or_else(|| (0..pool.len()).max_by_key(|&i| pool[i].len()));
        let mut v = pick.map(|i| pool.swap_remove(i)).unwrap_or_default();
        if v.len() < len {
            v.resize(len, 0.0);
        }
        v
    })
}

/// Hands `v` back for the next run on this thread.
pub fn give(v: Vec<f32>) {
    if v.capacity() == 0 {
        return;
    }
    POOL.with(|p| {
        let mut pool = p.borrow_mut();
        pool.push(v);
        if pool.len() > MAX_BUFFERS {
            let smallest = (0..pool.len()).min_by_key(|&i| pool[i].capacity());
            if let Some(i) = smallest {
                pool.swap_remove(i);
            }
        }
    });
}

/// Values the calling thread's scratch holds.
#[cfg(test)]
fn held() -> usize {
    POOL.with(|p| p.borrow().iter().map(Vec::len).sum())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_are_reused_best_fit_and_grown_only_when_none_fits() {
        let before = held();
        let a = take(1000);
        let b = take(10);
        assert_eq!((a.len(), b.len()), (1000, 10));
        give(a);
        give(b);
        let held_now = held();
        // 5 fits in the 10 buffer, and 500 in the 1000 one: nothing new,
        // and each keeps its length.
        let (d, c) = (take(5), take(500));
        assert_eq!((c.len(), d.len()), (1000, 10));
        give(c);
        give(d);
        assert_eq!(held(), held_now);
        // 2000 fits in none: the largest grows.
        let e = take(2000);
        assert!(e.len() == 2000 && held() == 10 + before);
        give(e);
    }
}
