//! Ungrouped convolution as an indirect GEMM (XNNPACK's idea), a second
//! fast path beside `conv2d::conv2d_gemm`: no im2col copy. Channels are the
//! innermost axis of the image, so the patch row of an output pixel at one
//! kernel tap is `cin` contiguous input values, read where they lie (or
//! from a row of zeros where the window leaves the image). The weight is
//! packed once per run into panels of `NR` output channels, k-major, so one
//! step of k is `NR` contiguous weights against `MR` broadcast inputs:
//! `MR × NR` accumulators that stay in vector registers (8 × 32 with
//! AVX-512, 6 × 16 with AVX2; chosen at run time). `tests/reference.rs`
//! holds every instruction set to `conv2d::conv2d_reference`.

use rayon::prelude::*;

use super::conv2d::conv_activate;
use crate::ops::Conv2d;

/// The instruction sets the kernel is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// 8 rows × 32 channels (16 zmm accumulators).
    Avx512,
    /// 6 rows × 16 channels (12 ymm accumulators).
    Avx2,
    /// The same tile as AVX2, compiled for the baseline target.
    Portable,
}

impl Isa {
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
            Isa::Avx512 => std::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The kernel for `op` on this CPU, or None where the im2col path is
    /// faster: under 16 input channels a tap is too short to pay for its
    /// pointers (the detector's first layer, 3 channels: 16 ms here against
    /// 6.7 through im2col). At most 16 output channels take the 16-wide tile
    /// even with AVX-512, which would leave half of each 32-wide one empty.
    pub fn for_op(op: &Conv2d) -> Option<Isa> {
        if op.groups != 1 || op.cin < 16 {
            return None;
        }
        Some(match Isa::detect() {
            Isa::Avx512 if op.cout <= 16 => Isa::Avx2,
            isa => isa,
        })
    }

    /// `(MR, NR)`: output pixels × output channels per tile.
    fn tile(self) -> (usize, usize) {
        match self {
            Isa::Avx512 => (8, 32),
            Isa::Avx2 | Isa::Portable => (6, 16),
        }
    }
}

/// Output pixels per parallel block: enough tiles to amortise a task, few
/// enough that every core gets many.
const BLOCK_ROWS: usize = 48;

/// `y = act(conv(x, w) + bias)` for `groups == 1` on `isa` (which must be
/// [`Isa::available`]; the best one is [`Isa::detect`]).
///
/// # Panics
/// For grouped convolutions, an `isa` this CPU lacks, or slices shorter
/// than the op's shapes say (the graph checks every operand's length).
pub fn conv2d_indirect(
    op: &Conv2d,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    isa: Isa,
) {
    assert_eq!(
        op.groups, 1,
        "conv2d_indirect computes ungrouped convolutions"
    );
    assert!(isa.available(), "this CPU lacks {isa:?}");
    let [oh, ow] = op.out_size();
    let m = op.batch * oh * ow;
    let (_, nr) = isa.tile();
    let packed = pack(w, op.cout, op.kernel[0] * op.kernel[1] * op.cin, nr);
    let zeros = vec![0f32; op.cin];
    let job = Job {
        op,
        x,
        w: &packed,
        bias,
        zeros: &zeros,
        size: [oh, ow],
    };
    y[..m * op.cout]
        .par_chunks_mut(BLOCK_ROWS * op.cout)
        .enumerate()
        .for_each(|(b, yb)| run_block(isa, &job, b * BLOCK_ROWS, yb));
}

/// `[cout, k]` → panels of `nr` channels, each `[k, nr]`, the channels past
/// `cout` zero.
fn pack(w: &[f32], cout: usize, k: usize, nr: usize) -> Vec<f32> {
    let panels = cout.div_ceil(nr);
    let mut out = vec![0f32; panels * k * nr];
    for co in 0..cout {
        let (p, j) = (co / nr, co % nr);
        for (kk, &v) in w[co * k..(co + 1) * k].iter().enumerate() {
            out[(p * k + kk) * nr + j] = v;
        }
    }
    out
}

/// What every block reads.
struct Job<'a> {
    op: &'a Conv2d,
    x: &'a [f32],
    w: &'a [f32],
    bias: Option<&'a [f32]>,
    zeros: &'a [f32],
    size: [usize; 2],
}

impl Job<'_> {
    /// Output pixel `p` as (image, row, column).
    fn pixel(&self, p: usize) -> [usize; 3] {
        let [oh, ow] = self.size;
        let (b, rest) = (p / (oh * ow), p % (oh * ow));
        [b, rest / ow, rest % ow]
    }

    /// The `cin` inputs output pixel `[b, oy, ox]` reads at kernel tap
    /// `[ky, kx]`: where they lie, or zeros where the window leaves the image.
    fn patch(&self, [b, oy, ox]: [usize; 3], [ky, kx]: [usize; 2]) -> *const f32 {
        let op = self.op;
        let iy = (oy * op.stride[0] + ky).checked_sub(op.pad[0]);
        let ix = (ox * op.stride[1] + kx).checked_sub(op.pad[1]);
        match (iy, ix) {
            (Some(iy), Some(ix)) if iy < op.height && ix < op.width => {
                self.x[((b * op.height + iy) * op.width + ix) * op.cin..][..op.cin].as_ptr()
            }
            _ => self.zeros.as_ptr(),
        }
    }
}

/// The block of output pixels from `first` into `y`, on `isa`: every
/// `MR × NR` tile, rows past the block's end repeating its last pixel (and
/// not stored). Panels outside, tiles inside: one panel of the weight
/// (`taps · cin · NR` values) stays in the cache while the block's tiles
/// pass over it.
fn run_block(isa: Isa, job: &Job, first: usize, y: &mut [f32]) {
    let (mr, nr) = isa.tile();
    let (cin, cout) = (job.op.cin, job.op.cout);
    let taps = job.op.kernel[0] * job.op.kernel[1];
    let rows = y.len() / cout;
    let tiles = rows.div_ceil(mr);
    let mut patches: Vec<*const f32> = Vec::with_capacity(tiles * taps * mr);
    for tile in 0..tiles {
        let n = mr.min(rows - tile * mr);
        let pixels: [[usize; 3]; 8] =
            std::array::from_fn(|r| job.pixel(first + tile * mr + r.min(n - 1)));
        for t in 0..taps {
            let tap = [t / job.op.kernel[1], t % job.op.kernel[1]];
            patches.extend(pixels[..mr].iter().map(|&px| job.patch(px, tap)));
        }
    }
    let mut acc = [0f32; 8 * 32];
    for panel in 0..cout.div_ceil(nr) {
        let w = &job.w[panel * taps * cin * nr..(panel + 1) * taps * cin * nr];
        for (tile, ptrs) in patches.chunks_exact(taps * mr).enumerate() {
            let n = mr.min(rows - tile * mr);
            tile_on(isa, ptrs, w, cin, &mut acc);
            store(
                job,
                &acc[..mr * nr],
                nr,
                &mut y[tile * mr * cout..],
                n,
                panel * nr,
            );
        }
    }
}

/// One tile's sums into `acc` (`MR` rows of `NR`): `patches[t·MR + r]` is
/// where row r's `cin` inputs at tap t start, `w` the panel, `[taps·cin, NR]`.
fn tile_on(isa: Isa, patches: &[*const f32], w: &[f32], cin: usize, acc: &mut [f32; 256]) {
    let (mr, nr) = isa.tile();
    assert_eq!(w.len(), patches.len() / mr * cin * nr);
    match isa {
        // SAFETY: `conv2d_indirect` checked the CPU's features, every patch
        // pointer is the start of `cin` readable values (`Job::patch`), and
        // `w` holds `taps · cin · NR` values (asserted).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { x86::tile_avx512(patches, w.as_ptr(), cin, acc) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::tile_avx2(patches, w.as_ptr(), cin, acc) },
        _ => tile_portable(patches, w, cin, acc),
    }
}

/// The portable tile, 6 × 16, for CPUs without AVX2.
fn tile_portable(patches: &[*const f32], w: &[f32], cin: usize, acc: &mut [f32; 256]) {
    acc.fill(0.0);
    for (t, rows) in patches.chunks_exact(6).enumerate() {
        for c in 0..cin {
            let wc = &w[(t * cin + c) * 16..][..16];
            for (r, &row) in rows.iter().enumerate() {
                // SAFETY: each patch pointer starts `cin` values (`Job::patch`).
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

    /// 8 rows × 32 channels: 16 zmm accumulators, 2 weight loads and 8
    /// broadcasts per 16 FMAs.
    ///
    /// # Safety
    /// AVX-512F; each patch pointer starts `cin` readable values; `w` holds
    /// `patches.len() / 8 · cin · 32` values.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn tile_avx512(
        patches: &[*const f32],
        w: *const f32,
        cin: usize,
        out: &mut [f32; 256],
    ) {
        let mut acc = [_mm512_setzero_ps(); 16];
        let mut w = w;
        for rows in patches.chunks_exact(8) {
            for c in 0..cin {
                let (w0, w1) = (_mm512_loadu_ps(w), _mm512_loadu_ps(w.add(16)));
                w = w.add(32);
                for r in 0..8 {
                    let v = _mm512_set1_ps(*rows[r].add(c));
                    acc[2 * r] = _mm512_fmadd_ps(v, w0, acc[2 * r]);
                    acc[2 * r + 1] = _mm512_fmadd_ps(v, w1, acc[2 * r + 1]);
                }
            }
        }
        for (i, a) in acc.iter().enumerate() {
            _mm512_storeu_ps(out.as_mut_ptr().add(16 * i), *a);
        }
    }

    /// 6 rows × 16 channels: 12 ymm accumulators, 2 weight loads and 6
    /// broadcasts per 12 FMAs.
    ///
    /// # Safety
    /// AVX2 and FMA; each patch pointer starts `cin` readable values; `w`
    /// holds `patches.len() / 6 · cin · 16` values.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn tile_avx2(
        patches: &[*const f32],
        w: *const f32,
        cin: usize,
        out: &mut [f32; 256],
    ) {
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
        for (i, a) in acc.iter().enumerate() {
            _mm256_storeu_ps(out.as_mut_ptr().add(8 * i), *a);
        }
    }
}

/// The tile's first `n` rows (`acc`, rows of `nr`), channels `c0..` that
/// exist, with the bias and activation.
fn store(job: &Job, acc: &[f32], nr: usize, y: &mut [f32], n: usize, c0: usize) {
    let cout = job.op.cout;
    let width = nr.min(cout - c0);
    for (r, row) in acc.chunks_exact(nr).enumerate().take(n) {
        let out = &mut y[r * cout + c0..r * cout + c0 + width];
        for (j, o) in out.iter_mut().enumerate() {
            *o = conv_activate(job.op.act, row[j] + job.bias.map_or(0.0, |b| b[c0 + j]));
        }
    }
}
