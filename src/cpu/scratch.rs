//! Scratch buffers lent to the CPU plans for the length of one run
//! ([`super::CpuPlan`]): plans that run one after another share the memory
//! of their intermediates, so the process holds what runs at once (the
//! largest plan's, or the parts side by side) and not every plan's. One
//! pool for every thread: a plan moved into rayon's pool runs on whichever
//! thread is free, and a pool per thread held the detector's 50 MB twice.
//! A buffer is taken best-fit and grown only where none is large enough;
//! contents are not cleared (every op writes its whole output, as slot
//! reuse inside a plan already needs).

use std::sync::Mutex;

/// Buffers the pool keeps at most; past it the smallest is freed.
const MAX_BUFFERS: usize = 64;

/// Buffers not lent out.
pub struct Pool(Mutex<Vec<Vec<f32>>>);

static SHARED: Pool = Pool::new();

/// A buffer of at least `len` values from the process's pool ([`Pool::take`]).
pub fn take(len: usize) -> Vec<f32> {
    SHARED.take(len)
}

/// Hands `v` back to the process's pool for the next run.
pub fn give(v: Vec<f32>) {
    SHARED.give(v);
}

impl Pool {
    /// An empty pool.
    pub const fn new() -> Self {
        Pool(Mutex::new(Vec::new()))
    }

    fn buffers(&self) -> std::sync::MutexGuard<'_, Vec<Vec<f32>>> {
        // A thread that panicked holding it left whole buffers behind.
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A buffer of at least `len` values (the caller slices it): the
    /// smallest kept one that holds it, else the largest grown, else a new
    /// one. A kept buffer keeps its length, so a run zeroes nothing it had
    /// before.
    pub fn take(&self, len: usize) -> Vec<f32> {
        let picked = {
            let mut pool = self.buffers();
            let fits = (0..pool.len())
                .filter(|&i| pool[i].len() >= len)
                .min_by_key(|&i| pool[i].len());
            let pick = fits.or_else(|| (0..pool.len()).max_by_key(|&i| pool[i].len()));
            pick.map(|i| pool.swap_remove(i))
        };
        // Grown outside the lock: the other threads' runs go on meanwhile.
        let mut v = picked.unwrap_or_default();
        if v.len() < len {
            v.resize(len, 0.0);
        }
        v
    }

    /// Hands `v` back.
    pub fn give(&self, v: Vec<f32>) {
        if v.capacity() == 0 {
            return;
        }
        let mut pool = self.buffers();
        pool.push(v);
        if pool.len() > MAX_BUFFERS {
            let smallest = (0..pool.len()).min_by_key(|&i| pool[i].capacity());
            if let Some(i) = smallest {
                pool.swap_remove(i);
            }
        }
    }

    /// Values the pool holds.
    #[cfg(test)]
    fn held(&self) -> usize {
        self.buffers().iter().map(Vec::len).sum()
    }
}

impl Default for Pool {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_are_reused_best_fit_and_grown_only_when_none_fits() {
        let pool = Pool::new();
        let a = pool.take(1000);
        let b = pool.take(10);
        assert_eq!((a.len(), b.len()), (1000, 10));
        pool.give(a);
        pool.give(b);
        assert_eq!(pool.held(), 1010);
        // 5 fits in the 10 buffer, and 500 in the 1000 one: nothing new,
        // and each keeps its length.
        let (d, c) = (pool.take(5), pool.take(500));
        assert_eq!((c.len(), d.len()), (1000, 10));
        pool.give(c);
        pool.give(d);
        assert_eq!(pool.held(), 1010);
        // 2000 fits in none: the largest grows.
        let e = pool.take(2000);
        assert!(e.len() == 2000 && pool.held() == 10);
        pool.give(e);
        assert_eq!(pool.held(), 2010);
    }
}
