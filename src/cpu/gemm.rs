//! The register-tiled GEMM micro-kernels the CPU fast paths share: a tile
//! of `MR` rows × `NR` columns whose accumulators stay in vector registers
//! (8 × 16, 8 × 32 or 8 × 48 with AVX-512, 6 × 16 with AVX2 + FMA, a
//! portable 6 × 16 elsewhere; chosen at run time). The left operand is
//! read through one pointer per row and step (so a convolution's rows can
//! be patches read where they lie, `cpu::conv_indirect`), the right one
//! from panels of `NR` columns packed k-major ([`pack`]), so one step of k
//! is `NR` contiguous values against `MR` broadcast ones. `tests/reference.rs` holds every
//! instruction set to the references.

use rayon::prelude::*;

/// The instruction sets the kernel is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// 8 rows × 32 channels (16 zmm accumulators).
    Avx512,
    /// 8 rows × 16 channels (8 zmm accumulators), for at most 16 columns.
    Avx512Half,
    /// 8 rows × 48 channels (24 zmm accumulators), for widths that fill
    /// 48-wide panels better than 32-wide ones (an attention head of 48).
    Avx512Wide,
    /// 6 rows × 16 channels (12 ymm accumulators).
    Avx2,
    /// The same tile as AVX2, compiled for the baseline target.
    Portable,
}

impl Isa {
    /// Every instruction set there is a kernel for.
    pub const ALL: [Isa; 5] = [
        Isa::Avx512,
        Isa::Avx512Half,
        Isa::Avx512Wide,
        Isa::Avx2,
        Isa::Portable,
    ];

    /// The widest this CPU runs.
    pub fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Whether this CPU runs it.
    pub fn available(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 | Isa::Avx512Half | Isa::Avx512Wide => {
                std::is_x86_feature_detected!("avx512f")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The tile for `n` output columns on this CPU: with AVX-512, the
    /// width whose panels leave the fewest columns empty (at most 16 would
    /// leave half of each 32-wide panel empty; 48 leaves a third of two
    /// 32-wide panels empty), 32 where 48 is no better.
    pub fn for_width(n: usize) -> Isa {
        match Isa::detect() {
            Isa::Avx512 if n <= 16 => Isa::Avx512Half,
            Isa::Avx512 if n.next_multiple_of(48) < n.next_multiple_of(32) => Isa::Avx512Wide,
            isa => isa,
        }
    }

    /// `(MR, NR)`: output pixels × output channels per tile.
    pub fn tile(self) -> (usize, usize) {
        match self {
            Isa::Avx512 => (8, 32),
            Isa::Avx512Half => (8, 16),
            Isa::Avx512Wide => (8, 48),
            Isa::Avx2 | Isa::Portable => (6, 16),
        }
    }
}

/// `[n, k]` (PyTorch's weight layout) → panels of `nr` columns, each
/// `[k, nr]`, the columns past `n` zero.
pub fn pack(w: &[f32], n: usize, k: usize, nr: usize) -> Vec<f32> {
    let mut out = vec![0f32; n.div_ceil(nr) * k * nr];
    pack_rows_into(w, [n, k, k], nr, &mut out);
    out
}

/// As [`pack`], column `j`'s `k` values starting at `w[j · stride]`, into `out`.
/// Written in order, each panel row once (attention packs its keys so on
/// every call).
pub(crate) fn pack_rows_into(w: &[f32], [n, k, stride]: [usize; 3], nr: usize, out: &mut [f32]) {
    for p in 0..n.div_ceil(nr) {
        let width = nr.min(n - p * nr);
        let cols = &w[p * nr * stride..];
        for kk in 0..k {
            let dst = &mut out[(p * k + kk) * nr..(p * k + kk + 1) * nr];
            for (j, o) in dst[..width].iter_mut().enumerate() {
                *o = cols[j * stride + kk];
            }
            dst[width..].fill(0.0);
        }
    }
}

/// Panels of `nr` columns from a k-major source: step `kk`'s `n` values
/// start at `w[kk · stride]` (so each panel row is one copy).
pub(crate) fn pack_steps_into(w: &[f32], [n, k, stride]: [usize; 3], nr: usize, out: &mut [f32]) {
    for p in 0..n.div_ceil(nr) {
        let width = nr.min(n - p * nr);
        for kk in 0..k {
            let dst = &mut out[(p * k + kk) * nr..(p * k + kk + 1) * nr];
            dst[..width].copy_from_slice(&w[kk * stride + p * nr..][..width]);
            dst[width..].fill(0.0);
        }
    }
}

/// Room for the largest tile's sums, `MR · NR` values.
pub(crate) const ACC: usize = 8 * 48;

/// One tile's sums, `MR` rows of `NR`.
pub(crate) type Acc = [f32; ACC];

/// One tile's sums into `acc` (`MR` rows of `NR`): `rows[t·MR + r]` is
/// where row r's `cin` inputs at tap t start, `w` the panel, `[taps·cin, NR]`.
///
/// # Safety
/// Each pointer in `rows` starts `cin` readable values.
///
/// # Panics
/// When this CPU lacks `isa`, or `w` is not `taps · cin · NR` long.
pub(crate) unsafe fn tile(isa: Isa, rows: &[*const f32], w: &[f32], cin: usize, acc: &mut Acc) {
    let (mr, nr) = isa.tile();
    assert!(isa.available(), "this CPU lacks {isa:?}");
    assert_eq!(w.len(), rows.len() / mr * cin * nr);
    match isa {
        // SAFETY: the CPU has the features (asserted), every row pointer
        // starts `cin` readable values (the caller's promise), and `w` holds
        // `taps · cin · NR` values (asserted).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 | Isa::Avx512Half | Isa::Avx512Wide => unsafe {
            x86::tile_avx512(isa, rows, w.as_ptr(), cin, Out::acc(acc, isa), nr)
        },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::tile_avx2(rows, w.as_ptr(), cin, Out::acc(acc, isa)) },
        _ => tile_portable(rows, w, cin, acc),
    }
}

/// Where a tile's sums go: its first `rows` rows, each `NR` values, `ld`
/// apart from `ptr`; added to what is there with `add`; then, where `bias`
/// is not null, the bias added (`bias` starts the tile's first column's,
/// `NR` readable values) and `clamp` applied.
#[derive(Clone, Copy)]
pub(crate) struct Out {
    ptr: *mut f32,
    ld: usize,
    rows: usize,
    add: bool,
    bias: *const f32,
    clamp: Clamp,
}

/// The activation a tile applies to its sums, after the bias, as it
/// stores them (a convolution's: one pass over its output fewer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Clamp {
    /// None.
    None,
    /// `v.max(0)` (a NaN gives 0, as `f32::max`).
    Relu,
    /// `v.clamp(0, 6)` (a NaN stays NaN, as `f32::clamp`): MobileNet's.
    Relu6,
    /// v for v ≥ 0, `slope · v` below, for a slope in [0, 1] (where it
    /// equals `max(v, slope · v)`, which is what the lanes compute).
    Leaky(f32),
}

impl Clamp {
    /// The tile's form of a convolution's `act`, or None where the tile
    /// does not apply it (SiLU, a leaky slope outside [0, 1]).
    pub(crate) fn of(act: crate::ops::ConvActivation) -> Option<Clamp> {
        use crate::ops::ConvActivation as A;
        match act {
            A::None => Some(Clamp::None),
            A::Relu => Some(Clamp::Relu),
            A::Relu6 => Some(Clamp::Relu6),
            A::LeakyRelu(s) if (0.0..=1.0).contains(&s) => Some(Clamp::Leaky(s)),
            _ => None,
        }
    }

    #[inline(always)]
    fn apply(self, v: f32) -> f32 {
        match self {
            Clamp::None => v,
            Clamp::Relu => v.max(0.0),
            Clamp::Relu6 => v.clamp(0.0, 6.0),
            Clamp::Leaky(s) => {
                if v >= 0.0 {
                    v
                } else {
                    s * v
                }
            }
        }
    }
}

impl Out {
    /// `rows` rows of sums stored from `ptr`, `ld` values apart.
    pub(crate) fn rows(ptr: *mut f32, ld: usize, rows: usize) -> Out {
        Out {
            ptr,
            ld,
            rows,
            add: false,
            bias: std::ptr::null(),
            clamp: Clamp::None,
        }
    }

    /// These rows, `bias` added and `clamp` applied (see [`Out`]).
    pub(crate) fn with_bias(self, bias: &[f32], clamp: Clamp) -> Out {
        Out {
            bias: bias.as_ptr(),
            clamp,
            ..self
        }
    }

    /// A whole tile of `isa` into `acc`, its rows `NR` apart.
    fn acc(acc: &mut Acc, isa: Isa) -> Out {
        let (mr, nr) = isa.tile();
        Out::rows(acc.as_mut_ptr(), nr, mr)
    }
}

/// [`tile`], its first `out.rows` rows (`width` of their `NR` values) stored
/// or added where `out` says, with its bias and activation. The AVX-512
/// tiles write there themselves (masked stores at any width), and so does
/// the AVX2 tile at full width: a round trip through `acc` cost attention
/// (whose scores sum over only k = 48) 5 % of its time.
///
/// # Safety
/// As [`tile`]; and each of `out`'s rows holds `width` writable values.
pub(crate) unsafe fn tile_into(
    isa: Isa,
    rows: &[*const f32],
    w: &[f32],
    cin: usize,
    out: Out,
    width: usize,
    acc: &mut Acc,
) {
    let (mr, nr) = isa.tile();
    #[cfg(target_arch = "x86_64")]
    if matches!(isa, Isa::Avx512 | Isa::Avx512Half | Isa::Avx512Wide)
        || (isa == Isa::Avx2 && width == nr)
    {
        assert!(isa.available(), "this CPU lacks {isa:?}");
        let taps = rows.len() / mr;
        assert!(rows.len() == taps * mr && w.len() == taps * cin * nr);
        assert!(out.rows <= mr && width <= nr);
        // SAFETY: the CPU has the features (asserted), the rows and `w` are
        // as `tile` needs (the caller's promise and the assert), and `out`'s
        // rows hold `width` writable values (the caller's promise).
        return unsafe {
            if isa == Isa::Avx2 {
                x86::tile_avx2(rows, w.as_ptr(), cin, out)
            } else {
                x86::tile_avx512(isa, rows, w.as_ptr(), cin, out, width)
            }
        };
    }
    // SAFETY: the caller's promise.
    unsafe { tile(isa, rows, w, cin, acc) };
    for r in 0..out.rows.min(mr) {
        // SAFETY: row r of `out` holds `width` writable values.
        let row = unsafe { std::slice::from_raw_parts_mut(out.ptr.add(r * out.ld), width) };
        let sums = &mut acc[r * nr..r * nr + width];
        if !out.bias.is_null() {
            // SAFETY: `bias` starts `NR` readable values (`Out`'s contract).
            let bias = unsafe { std::slice::from_raw_parts(out.bias, width) };
            for (j, s) in sums.iter_mut().enumerate() {
                let v = if out.add { *s + row[j] } else { *s };
                *s = out.clamp.apply(v + bias[j]);
            }
            row.copy_from_slice(sums);
        } else {
            put_row(row, sums, out.add);
        }
    }
}

/// The portable tile, 6 × 16, for CPUs without AVX2.
fn tile_portable(patches: &[*const f32], w: &[f32], cin: usize, acc: &mut Acc) {
    acc.fill(0.0);
    for (t, rows) in patches.chunks_exact(6).enumerate() {
        for c in 0..cin {
            let wc = &w[(t * cin + c) * 16..][..16];
            for (r, &row) in rows.iter().enumerate() {
                // SAFETY: each row pointer starts `cin` values (`tile`'s contract).
                let v = unsafe { *row.add(c) };
                for j in 0..16 {
                    acc[r * 16 + j] = v.mul_add(wc[j], acc[r * 16 + j]);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// The AVX-512 tile of `isa` (8 rows × 16, 32 or 48 channels): its
    /// first `out.rows` rows, `width` values each, stored (or added) where
    /// `out` says.
    ///
    /// # Safety
    /// AVX-512F; `isa` is an AVX-512 tile; each patch pointer starts `cin`
    /// readable values; `w` holds `patches.len() / 8 · cin · NR` values;
    /// each of `out`'s rows holds `width` (≤ NR) writable values.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn tile_avx512(
        isa: super::Isa,
        patches: &[*const f32],
        w: *const f32,
        cin: usize,
        out: super::Out,
        width: usize,
    ) {
        match isa {
            super::Isa::Avx512Half => tile_zmm::<1>(patches, w, cin, out, width),
            super::Isa::Avx512 => tile_zmm::<2>(patches, w, cin, out, width),
            super::Isa::Avx512Wide => tile_zmm::<3>(patches, w, cin, out, width),
            _ => unreachable!("{isa:?} is not an AVX-512 tile"),
        }
    }

    /// 8 rows × 16·`V` channels: 8·`V` zmm accumulators, `V` weight loads
    /// and 8 broadcasts per 8·`V` FMAs (with `V` = 1, still enough chains
    /// in flight for two FMA ports).
    ///
    /// # Safety
    /// As [`tile_avx512`], with NR = 16·`V`.
    #[target_feature(enable = "avx512f")]
    unsafe fn tile_zmm<const V: usize>(
        patches: &[*const f32],
        w: *const f32,
        cin: usize,
        out: super::Out,
        width: usize,
    ) {
        let mut acc = [[_mm512_setzero_ps(); V]; 8];
        let mut w = w;
        for rows in patches.chunks_exact(8) {
            for c in 0..cin {
                let mut wv = [_mm512_setzero_ps(); V];
                for (v, wv) in wv.iter_mut().enumerate() {
                    *wv = _mm512_loadu_ps(w.add(16 * v));
                }
                w = w.add(16 * V);
                for (row, acc) in rows.iter().zip(&mut acc) {
                    let x = _mm512_set1_ps(*row.add(c));
                    for (a, wv) in acc.iter_mut().zip(&wv) {
                        *a = _mm512_fmadd_ps(x, *wv, *a);
                    }
                }
            }
        }
        for (r, acc) in acc.iter().enumerate().take(out.rows) {
            let at = out.ptr.add(r * out.ld);
            for (v, a) in acc.iter().enumerate() {
                let left = width.saturating_sub(16 * v).min(16);
                if left == 0 {
                    break;
                }
                // Masked-off lanes are neither read nor written (nor fault).
                let mask = ((1u32 << left) - 1) as __mmask16;
                let mut a = *a;
                if out.add {
                    a = _mm512_add_ps(a, _mm512_maskz_loadu_ps(mask, at.add(16 * v)));
                }
                if !out.bias.is_null() {
                    a = _mm512_add_ps(a, _mm512_maskz_loadu_ps(mask, out.bias.add(16 * v)));
                    a = match out.clamp {
                        super::Clamp::None => a,
                        // The sum first: maxps returns its second operand
                        // for a NaN, 0 as `f32::max` does.
                        super::Clamp::Relu => _mm512_max_ps(a, _mm512_setzero_ps()),
                        // The sum second: a NaN passes both, as `f32::clamp`.
                        super::Clamp::Relu6 => _mm512_min_ps(
                            _mm512_set1_ps(6.0),
                            _mm512_max_ps(_mm512_setzero_ps(), a),
                        ),
                        super::Clamp::Leaky(s) => {
                            _mm512_max_ps(a, _mm512_mul_ps(a, _mm512_set1_ps(s)))
                        }
                    };
                }
                _mm512_mask_storeu_ps(at.add(16 * v), mask, a);
            }
        }
    }

    /// 6 rows × 16 channels: 12 ymm accumulators, 2 weight loads and 6
    /// broadcasts per 12 FMAs; the first `out.rows` rows stored (or added)
    /// where `out` says.
    ///
    /// # Safety
    /// AVX2 and FMA; each patch pointer starts `cin` readable values; `w`
    /// holds `patches.len() / 6 · cin · 16` values; each of `out`'s rows
    /// holds 16 writable values.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn tile_avx2(patches: &[*const f32], w: *const f32, cin: usize, out: super::Out) {
        let mut acc = [_mm256_setzero_ps(); 12];
        let mut w = w;
        for rows in patches.chunks_exact(6) {
            for c in 0..cin {
                let (w0, w1) = (_mm256_loadu_ps(w), _mm256_loadu_ps(w.add(8)));
                w = w.add(16);
                for r in 0..6 {
                    let v = _mm256_set1_ps(*rows[r].add(c));
                    acc[2 * r] = _mm256_fmadd_ps(v, w0, acc[2 * r]);
                    acc[2 * r + 1] = _mm256_fmadd_ps(v, w1, acc[2 * r + 1]);
                }
            }
        }
        for r in 0..6 {
            if r < out.rows {
                let at = out.ptr.add(r * out.ld);
                let mut a = [acc[2 * r], acc[2 * r + 1]];
                for (h, a) in a.iter_mut().enumerate() {
                    if out.add {
                        *a = _mm256_add_ps(*a, _mm256_loadu_ps(at.add(8 * h)));
                    }
                    if !out.bias.is_null() {
                        *a = _mm256_add_ps(*a, _mm256_loadu_ps(out.bias.add(8 * h)));
                        *a = match out.clamp {
                            super::Clamp::None => *a,
                            // As in the AVX-512 tile.
                            super::Clamp::Relu => _mm256_max_ps(*a, _mm256_setzero_ps()),
                            super::Clamp::Relu6 => _mm256_min_ps(
                                _mm256_set1_ps(6.0),
                                _mm256_max_ps(_mm256_setzero_ps(), *a),
                            ),
                            super::Clamp::Leaky(s) => {
                                _mm256_max_ps(*a, _mm256_mul_ps(*a, _mm256_set1_ps(s)))
                            }
                        };
                    }
                    _mm256_storeu_ps(at.add(8 * h), *a);
                }
            }
        }
    }
}

/// Rows per block: a pass of the block's tiles over each panel in turn, so
/// a panel stays in the cache while it is used; blocks are what the cores
/// share. A multiple of every `MR`.
pub const BLOCK_ROWS: usize = 48;

/// Rows per block for `m` rows in tiles of `mr`, when the blocks are shared
/// out over the cores: [`BLOCK_ROWS`] while that gives every core several
/// blocks, fewer (whole tiles) where it would not, so that a small `m`
/// (a 13 × 13 feature map is 169 rows: 3½ blocks of 48) still splits
/// evenly instead of leaving one core a block behind.
pub fn block_rows(m: usize, mr: usize) -> usize {
    let parts = 4 * rayon::current_num_threads();
    let tiles = m.div_ceil(mr).div_ceil(parts).max(1);
    (tiles * mr).min(BLOCK_ROWS)
}

/// Steps of k per pass of a block's tiles: a panel's share (`K_BLOCK · NR`
/// values, 32 KiB at NR = 32) stays in the L1 cache while the tiles use it.
const K_BLOCK: usize = 256;

/// `y[m, n] = x[m, k] · wᵀ`, `w` packed by [`pack`] for `isa`'s `NR`; row
/// blocks on every core when `parallel`.
///
/// # Panics
/// When this CPU lacks `isa` or a slice is shorter than its shape says.
pub fn gemm_packed(
    isa: Isa,
    x: &[f32],
    w: &[f32],
    y: &mut [f32],
    shape: [usize; 3],
    parallel: bool,
) {
    gemm_packed_around(isa, x, w, y, shape, parallel, None, |_, _| {});
}

/// A block's rows of x (`[rows, k]`) → the rows the GEMM reads, as many.
pub type Prep<'a> = &'a (dyn Fn(&[f32], &mut [f32]) + Sync);

/// [`gemm_packed`], each block's rows of x first through `prep` (when
/// given) into a buffer of the thread's (a layer norm: its rows are read
/// from the cache, and no normalised copy of all of x is ever made), then
/// `then(first_row, rows)` on each block of whole rows of `y` as soon as
/// it is done, while it is still in the cache (a linear layer's bias,
/// activation and residual: a pass over all of `y` afterwards reads it
/// back from memory).
///
/// # Panics
/// As [`gemm_packed`].
#[allow(clippy::too_many_arguments)]
pub fn gemm_packed_around(
    isa: Isa,
    x: &[f32],
    w: &[f32],
    y: &mut [f32],
    shape: [usize; 3],
    parallel: bool,
    prep: Option<Prep>,
    then: impl Fn(usize, &mut [f32]) + Sync,
) {
    let jobs = Jobs {
        prep,
        epilogue: None,
    };
    gemm_packed_jobs(isa, x, w, y, shape, parallel, jobs, then);
}

/// Where the tiles of a GEMM's last pass over k add a bias and apply an
/// activation as they store their sums (a convolution's: no pass over `y`
/// afterwards, which would read it back from memory).
#[derive(Clone, Copy)]
pub(crate) struct Epilogue<'a> {
    /// The bias, zeros past `n` up to whole panels of `NR`.
    pub bias: &'a [f32],
    /// The activation after it.
    pub clamp: Clamp,
}

/// [`gemm_packed`] with the bias and activation of `epilogue` applied as
/// the tiles store.
///
/// # Panics
/// As [`gemm_packed`], and when the bias is not padded to whole panels.
pub(crate) fn gemm_packed_epilogue(
    isa: Isa,
    x: &[f32],
    w: &[f32],
    y: &mut [f32],
    [m, k, n]: [usize; 3],
    parallel: bool,
    epilogue: Epilogue,
) {
    assert_eq!(epilogue.bias.len(), n.div_ceil(isa.tile().1) * isa.tile().1);
    let jobs = Jobs {
        prep: None,
        epilogue: Some(epilogue),
    };
    gemm_packed_jobs(isa, x, w, y, [m, k, n], parallel, jobs, |_, _| {});
}

/// What each block does besides its tiles.
#[derive(Clone, Copy)]
struct Jobs<'a> {
    prep: Option<Prep<'a>>,
    epilogue: Option<Epilogue<'a>>,
}

#[allow(clippy::too_many_arguments)]
fn gemm_packed_jobs(
    isa: Isa,
    x: &[f32],
    w: &[f32],
    y: &mut [f32],
    [m, k, n]: [usize; 3],
    parallel: bool,
    jobs: Jobs,
    then: impl Fn(usize, &mut [f32]) + Sync,
) {
    let (_, nr) = isa.tile();
    assert!(x.len() >= m * k && y.len() >= m * n);
    assert_eq!(
        w.len(),
        n.div_ceil(nr) * k * nr,
        "w is not packed for {isa:?}"
    );
    if m == 0 || n == 0 {
        return;
    }
    let y = &mut y[..m * n];
    let rows = if parallel {
        block_rows(m, isa.tile().0)
    } else {
        BLOCK_ROWS
    };
    let block = |(b, yb): (usize, &mut [f32])| {
        let xb = &x[b * rows * k..][..yb.len() / n * k];
        match jobs.prep {
            Some(prep) => PREPPED.with_borrow_mut(|buf| {
                buf.resize(xb.len(), 0.0);
                prep(xb, buf);
                gemm_block(isa, buf, w, yb, [k, n], jobs.epilogue);
            }),
            None => gemm_block(isa, xb, w, yb, [k, n], jobs.epilogue),
        }
        then(b * rows, yb);
    };
    if parallel {
        y.par_chunks_mut(rows * n).enumerate().for_each(block);
    } else {
        y.chunks_mut(rows * n).enumerate().for_each(block);
    }
}

thread_local! {
    /// A block's rows of x after `prep` (at most [`BLOCK_ROWS`] · k values).
    static PREPPED: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// At most [`BLOCK_ROWS`] rows of `y`: panels outside, tiles inside; the
/// rows past the block's end repeat its last row (and are not stored).
fn gemm_block(
    isa: Isa,
    x: &[f32],
    w: &[f32],
    y: &mut [f32],
    [k, n]: [usize; 2],
    epilogue: Option<Epilogue>,
) {
    let rows = y.len() / n;
    let x = &x[..rows * k];
    let mut ptrs = [std::ptr::null::<f32>(); BLOCK_ROWS];
    for (r, p) in ptrs[..rows].iter_mut().enumerate() {
        *p = x[r * k..].as_ptr();
    }
    // SAFETY: each pointer starts a row of x, `k` values.
    unsafe { gemm_rows(isa, &ptrs[..rows], k, w, n, (y, n), epilogue) }
}

/// `y[r, ..n] = row_r · wᵀ` for the rows `rows` points at (at most
/// [`BLOCK_ROWS`]), row `r` of `y` at `y[r · ldy]`; the last pass over k
/// finished by `epilogue` where given.
///
/// # Safety
/// Each pointer in `rows` starts `k` readable values.
///
/// # Panics
/// When `y` or `w` is shorter than the shapes say.
pub(crate) unsafe fn gemm_rows(
    isa: Isa,
    rows: &[*const f32],
    k: usize,
    w: &[f32],
    n: usize,
    (y, ldy): (&mut [f32], usize),
    epilogue: Option<Epilogue>,
) {
    let (mr, nr) = isa.tile();
    let m = rows.len();
    assert!(m <= BLOCK_ROWS && (m == 0 || y.len() >= (m - 1) * ldy + n));
    let mut ptrs = [std::ptr::null::<f32>(); BLOCK_ROWS];
    let tiles = m.div_ceil(mr);
    for (r, p) in ptrs[..tiles * mr].iter_mut().enumerate() {
        *p = rows[r.min(m.saturating_sub(1))];
    }
    let mut acc = [0f32; ACC];
    let mut shifted = [std::ptr::null::<f32>(); BLOCK_ROWS];
    for panel in 0..n.div_ceil(nr) {
        let wp = &w[panel * k * nr..(panel + 1) * k * nr];
        let (c0, width) = (panel * nr, nr.min(n - panel * nr));
        for k0 in (0..k.max(1)).step_by(K_BLOCK) {
            let kc = K_BLOCK.min(k - k0);
            for (s, p) in shifted.iter_mut().zip(&ptrs[..tiles * mr]) {
                *s = p.wrapping_add(k0);
            }
            let wk = &wp[k0 * nr..(k0 + kc) * nr];
            for (t, rows_t) in shifted[..tiles * mr].chunks_exact(mr).enumerate() {
                let at = y[t * mr * ldy + c0..].as_mut_ptr();
                let mut out = Out {
                    add: k0 > 0,
                    ..Out::rows(at, ldy, mr.min(m - t * mr))
                };
                if let Some(e) = epilogue.filter(|_| k0 + kc >= k) {
                    out = out.with_bias(&e.bias[c0..], e.clamp);
                }
                // SAFETY: each pointer starts `k` values (the caller's
                // promise), so `k0 + kc` of them from its start; the tile's
                // rows of y hold `width` values from c0 (asserted above).
                unsafe { tile_into(isa, rows_t, wk, kc, out, width, &mut acc) };
            }
        }
    }
}

/// `out = sums`, or `out += sums` with `add`, eight at a time: a tile's row
/// is 16 or 32 values, and a `memcpy` call for each (what a copy of a
/// slice of unknown length becomes) cost attention a tenth of its time.
#[inline(always)]
fn put_row(out: &mut [f32], sums: &[f32], add: bool) {
    let mut outs = out.chunks_exact_mut(8);
    let mut ins = sums.chunks_exact(8);
    for (o, s) in (&mut outs).zip(&mut ins) {
        let (o, s): (&mut [f32; 8], &[f32; 8]) = (o.try_into().unwrap(), s.try_into().unwrap());
        if add {
            o.iter_mut().zip(s).for_each(|(o, s)| *o += s);
        } else {
            *o = *s;
        }
    }
    for (o, s) in outs.into_remainder().iter_mut().zip(ins.remainder()) {
        *o = if add { *o + s } else { *s };
    }
}
