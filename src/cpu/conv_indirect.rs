//! Ungrouped convolution as an indirect GEMM (XNNPACK's idea), a second
//! fast path beside `conv2d::conv2d_gemm`: no im2col copy. Channels are the
//! innermost axis of the image, so the patch row of an output pixel at one
//! kernel tap is `cin` contiguous input values, read where they lie (or
//! from a row of zeros where the window leaves the image), by the
//! register-tiled micro-kernels of `cpu::gemm` against the weight packed
//! into panels. Under 16 channels a tap is too short to pay for its
//! pointer, so there a tap is a whole window row instead, `kw · cin`
//! contiguous values (the detector's 3-channel first layer: 9 a row),
//! copied beside the block with its zeros where the row leaves the image.
//! `tests/reference.rs` holds every instruction set to
//! `conv2d::conv2d_reference`.

use rayon::prelude::*;

pub use super::gemm::Isa;
use super::gemm::{pack, tile, tile_into, Clamp, Out, BLOCK_ROWS};
use super::unary::conv_activate;
use crate::ops::{Conv2d, ConvActivation};

/// The kernel for `op` on this CPU, or None where im2col is the better
/// path (ungrouped, under 16 channels, one column wide: its taps are short
/// and cannot be window rows).
pub fn isa_for(op: &Conv2d) -> Option<Isa> {
    let taps_pay = op.cin >= ROW_TAPS_BELOW || op.kernel[1] > 1;
    (op.groups == 1 && taps_pay).then(|| Isa::for_width(op.cout))
}

/// Input channels below which a tap is a window row (see the module's doc).
const ROW_TAPS_BELOW: usize = 16;

/// `y = act(conv(x, w) + bias)` for `groups == 1` on `isa` (which must be
/// [`Isa::available`]; the best one is [`isa_for`]).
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
    let k = op.kernel[0] * op.kernel[1] * op.cin;
    let packed = pack(w, op.cout, k, isa.tile().1);
    conv2d_indirect_packed(op, x, (isa, &packed), bias, y);
}

/// As [`conv2d_indirect`], the weight already packed for `isa`
/// (`cpu::gemm::pack`).
///
/// # Panics
/// As [`conv2d_indirect`], or when `w` is not packed for `isa`.
pub fn conv2d_indirect_packed(
    op: &Conv2d,
    x: &[f32],
    (isa, w): (Isa, &[f32]),
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    assert_eq!(
        op.groups, 1,
        "conv2d_indirect computes ungrouped convolutions"
    );
    assert!(isa.available(), "this CPU lacks {isa:?}");
    let [oh, ow] = op.out_size();
    let m = op.batch * oh * ow;
    let (_, nr) = isa.tile();
    let k = op.kernel[0] * op.kernel[1] * op.cin;
    assert_eq!(
        w.len(),
        op.cout.div_ceil(nr) * k * nr,
        "w is not packed for {isa:?}"
    );
    let padded_bias = padded_bias(bias, op.cout, nr);
    if m == 0 || op.cout == 0 {
        return;
    }
    let zeros = vec![0f32; op.cin];
    let rows_as_taps = op.cin < ROW_TAPS_BELOW && op.kernel[1] > 1;
    let [kh, kw] = op.kernel;
    let job = Job {
        op,
        x,
        w,
        bias: &padded_bias,
        zeros: &zeros,
        size: [oh, ow],
        taps: if rows_as_taps {
            (0..kh).map(|ky| ky * op.width * op.cin).collect()
        } else {
            (0..kh * kw)
                .map(|t| ((t / kw) * op.width + t % kw) * op.cin)
                .collect()
        },
        rows_as_taps,
    };
    let out = Output::new(&mut y[..m * op.cout]);
    let blocks = m.div_ceil(BLOCK_ROWS);
    let [groups, per_group] = panel_groups(blocks, op.cout.div_ceil(nr));
    // Group-major, so the halves rayon first splits into hold equal work.
    (0..groups * blocks).into_par_iter().for_each(|j| {
        let (g, b) = (j / blocks, j % blocks);
        let rows = BLOCK_ROWS.min(m - b * BLOCK_ROWS);
        let panels = g * per_group..((g + 1) * per_group).min(op.cout.div_ceil(nr));
        // SAFETY: job j writes only its block's rows in its group's
        // panels, which no other job writes (`Output`).
        unsafe { run_block(isa, &job, [b * BLOCK_ROWS, rows], panels, out) };
    });
}

/// `[groups, panels per group]`: the weight's panels cut into groups when
/// the output has too few `blocks` to give every core several (a 13 × 13
/// map is 169 pixels, 3½ blocks of rows), so the jobs (a block in one
/// group's panels) split evenly over the cores.
pub(super) fn panel_groups(blocks: usize, panels: usize) -> [usize; 2] {
    let wanted = 4 * rayon::current_num_threads();
    let groups = wanted.div_ceil(blocks.max(1)).clamp(1, panels.max(1));
    let per_group = panels.div_ceil(groups).max(1);
    [panels.div_ceil(per_group).max(1), per_group]
}

/// The output, shared by the jobs: each writes only its own rows' channels
/// in its own panels, through [`Output::cells`], so no two jobs' slices meet.
#[derive(Clone, Copy)]
pub(super) struct Output {
    ptr: *mut f32,
    len: usize,
}

// SAFETY: the jobs write disjoint cells of one live buffer (see `Output`).
unsafe impl Send for Output {}
// SAFETY: as above.
unsafe impl Sync for Output {}

impl Output {
    /// The jobs' view of `y`, which must outlive every use of it.
    pub(super) fn new(y: &mut [f32]) -> Output {
        Output {
            ptr: y.as_mut_ptr(),
            len: y.len(),
        }
    }

    /// Where output pixel `r0`'s channel `c0` lies, the first of `rows`
    /// pixels' channels `c0..c0 + width` (`cout` apart).
    ///
    /// # Safety
    /// No other live slice covers them.
    pub(super) unsafe fn tile(
        &self,
        r0: usize,
        rows: usize,
        cout: usize,
        c0: usize,
        width: usize,
    ) -> *mut f32 {
        assert!(rows > 0 && (r0 + rows - 1) * cout + c0 + width <= self.len);
        // SAFETY: in bounds (asserted).
        unsafe { self.ptr.add(r0 * cout + c0) }
    }

    /// Output pixel `r`'s channels `c0..c0 + width`.
    ///
    /// # Safety
    /// No other live slice covers them.
    #[allow(clippy::mut_from_ref)]
    pub(super) unsafe fn cells(
        &self,
        r: usize,
        cout: usize,
        c0: usize,
        width: usize,
    ) -> &mut [f32] {
        assert!(r * cout + c0 + width <= self.len);
        // SAFETY: in bounds (asserted); unaliased (the caller's promise).
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(r * cout + c0), width) }
    }
}

/// What every block reads.
struct Job<'a> {
    op: &'a Conv2d,
    x: &'a [f32],
    w: &'a [f32],
    /// The bias, zero past `cout` up to whole panels.
    bias: &'a [f32],
    zeros: &'a [f32],
    size: [usize; 2],
    /// Each tap's offset from its window's start, for interior pixels.
    taps: Vec<usize>,
    /// Whether a tap is a window row (`kw · cin` values), not one position.
    rows_as_taps: bool,
}

impl Job<'_> {
    /// The block's output pixels from `first` as (image, row, column),
    /// stepped along instead of divided out for each.
    fn pixels(&self, first: usize, out: &mut [[usize; 3]]) {
        let [oh, ow] = self.size;
        let (b, rest) = (first / (oh * ow), first % (oh * ow));
        let mut px = [b, rest / ow, rest % ow];
        for o in out {
            *o = px;
            px[2] += 1;
            if px[2] == ow {
                px[2] = 0;
                px[1] += 1;
                if px[1] == oh {
                    px[1] = 0;
                    px[0] += 1;
                }
            }
        }
    }

    /// Taps per window and values per tap.
    fn tap_shape(&self) -> [usize; 2] {
        let [kh, kw] = self.op.kernel;
        if self.rows_as_taps {
            [kh, kw * self.op.cin]
        } else {
            [kh * kw, self.op.cin]
        }
    }

    /// The block's patch pointers into `patches`, tile by tile, tap by
    /// tap, row by row (`cpu::gemm::tile`'s order). The windows of pixels
    /// at the image's edges, where taps are window rows, are copied into
    /// `edges` (one slot of `taps · span` values per such pixel); only
    /// those are written, and both buffers are the thread's own, kept from
    /// block to block: zeroing a slot for every pixel and two fresh buffers
    /// per block took the first layer of the detector a third of its time.
    fn patches(
        &self,
        isa: Isa,
        [first, rows]: [usize; 2],
        (edges, patches): &mut (Vec<f32>, Vec<*const f32>),
    ) {
        let mr = isa.tile().0;
        let [taps, span] = self.tap_shape();
        let slots = rows.div_ceil(mr) * mr;
        let mut pixels = [[0usize; 3]; BLOCK_ROWS];
        self.pixels(first, &mut pixels[..rows]);
        let px = |slot: usize| pixels[slot.min(rows - 1)];
        let mut starts = [None; BLOCK_ROWS];
        for (slot, start) in starts[..slots].iter_mut().enumerate() {
            *start = self.interior(px(slot));
        }
        edges.clear();
        if self.rows_as_taps {
            let border = starts[..slots].iter().filter(|s| s.is_none()).count();
            edges.resize(border * taps * span, 0.0);
            let mut slots_at_edges = edges.chunks_exact_mut(taps * span);
            for slot in (0..slots).filter(|&s| starts[s].is_none()) {
                self.window_rows(px(slot), slots_at_edges.next().unwrap());
            }
        }
        patches.clear();
        patches.resize(slots * taps, std::ptr::null());
        let mut at_edges = edges.chunks_exact(taps * span);
        let tiles = patches
            .chunks_exact_mut(taps * mr)
            .zip(starts.chunks_exact(mr));
        for (t0, (tile, starts)) in tiles.enumerate() {
            for (r, start) in starts.iter().enumerate() {
                match (start, self.rows_as_taps) {
                    (Some(start), _) => {
                        for (t, off) in self.taps.iter().enumerate() {
                            tile[t * mr + r] = start.wrapping_add(*off);
                        }
                    }
                    (None, true) => {
                        let edge = at_edges.next().unwrap();
                        (0..taps).for_each(|t| tile[t * mr + r] = edge[t * span..].as_ptr());
                    }
                    (None, false) => {
                        let (kw, px) = (self.op.kernel[1], px(t0 * mr + r));
                        (0..taps).for_each(|t| tile[t * mr + r] = self.patch(px, [t / kw, t % kw]));
                    }
                }
            }
        }
    }

    /// Output pixel `[b, oy, ox]`'s window, row by row, into `out`
    /// (`kh · kw · cin`), zeros where it leaves the image.
    fn window_rows(&self, px: [usize; 3], out: &mut [f32]) {
        let [kh, kw] = self.op.kernel;
        let cin = self.op.cin;
        for t in 0..kh * kw {
            out[t * cin..(t + 1) * cin].copy_from_slice(self.patch_values(px, [t / kw, t % kw]));
        }
    }

    /// Where output pixel `[b, oy, ox]`'s window starts, when the whole
    /// window lies inside the image (most pixels): each tap's inputs are
    /// then a fixed offset from it ([`Job::taps`]), with no bounds to check.
    fn interior(&self, [b, oy, ox]: [usize; 3]) -> Option<*const f32> {
        let op = self.op;
        let iy = (oy * op.stride[0]).checked_sub(op.pad[0])?;
        let ix = (ox * op.stride[1]).checked_sub(op.pad[1])?;
        let inside = iy + op.kernel[0] <= op.height && ix + op.kernel[1] <= op.width;
        inside.then(|| self.x[((b * op.height + iy) * op.width + ix) * op.cin..].as_ptr())
    }

    /// The `cin` inputs output pixel `[b, oy, ox]` reads at kernel tap
    /// `[ky, kx]`: where they lie, or zeros where the window leaves the image.
    fn patch(&self, px: [usize; 3], tap: [usize; 2]) -> *const f32 {
        self.patch_values(px, tap).as_ptr()
    }

    /// The values [`Job::patch`] points at.
    fn patch_values(&self, [b, oy, ox]: [usize; 3], [ky, kx]: [usize; 2]) -> &[f32] {
        let op = self.op;
        let iy = (oy * op.stride[0] + ky).checked_sub(op.pad[0]);
        let ix = (ox * op.stride[1] + kx).checked_sub(op.pad[1]);
        match (iy, ix) {
            (Some(iy), Some(ix)) if iy < op.height && ix < op.width => {
                &self.x[((b * op.height + iy) * op.width + ix) * op.cin..][..op.cin]
            }
            _ => &self.zeros[..op.cin],
        }
    }
}

/// The block of `rows` output pixels from `first`, in the weight's
/// `panels`, on `isa`: every `MR × NR` tile, rows past the block's end
/// repeating its last pixel (and not stored). Panels outside, tiles
/// inside: one panel of the weight (`taps · cin · NR` values) stays in the
/// cache while the block's tiles pass over it.
///
/// # Safety
/// No other live slice covers those rows' channels in those panels of `out`.
unsafe fn run_block(
    isa: Isa,
    job: &Job,
    [first, rows]: [usize; 2],
    panels: std::ops::Range<usize>,
    out: Output,
) {
    let (mr, nr) = isa.tile();
    let cout = job.op.cout;
    let [taps, cin] = job.tap_shape();
    let mut buffers = BUFFERS.take();
    job.patches(isa, [first, rows], &mut buffers);
    let patches = &buffers.1;
    let mut acc = [0f32; super::gemm::ACC];
    let clamp = Clamp::of(job.op.act);
    for panel in panels {
        let w = &job.w[panel * taps * cin * nr..(panel + 1) * taps * cin * nr];
        let bias = &job.bias[panel * nr..(panel + 1) * nr];
        let width = nr.min(cout - panel * nr);
        for (tile_i, ptrs) in patches.chunks_exact(taps * mr).enumerate() {
            let (r0, taken) = (first + tile_i * mr, mr.min(rows - tile_i * mr));
            if let Some(clamp) = clamp {
                // SAFETY: this job's rows and panel (the caller's promise).
                let at = unsafe { out.tile(r0, taken, cout, panel * nr, width) };
                let to = Out::rows(at, cout, taken).with_bias(bias, clamp);
                // SAFETY: every pointer starts a tap's `cin` values
                // (`Job::patches`); the tile's rows hold `width` values.
                unsafe { tile_into(isa, ptrs, w, cin, to, width, &mut acc) };
                continue;
            }
            // SAFETY: every pointer starts a tap's `cin` values (`Job::patches`).
            unsafe { tile(isa, ptrs, w, cin, &mut acc) };
            for (r, sums) in acc
                .chunks_exact(nr)
                .take(mr.min(rows - tile_i * mr))
                .enumerate()
            {
                let at = first + tile_i * mr + r;
                // SAFETY: this job's row and panel (the caller's promise).
                let cells = unsafe { out.cells(at, cout, panel * nr, width) };
                store(job.op.act, &sums[..width], &bias[..width], cells);
            }
        }
    }
    BUFFERS.set(buffers);
}

thread_local! {
    /// A block's window copies at the image's edges and its patch
    /// pointers ([`Job::patches`]), kept for the thread's next block.
    static BUFFERS: std::cell::Cell<(Vec<f32>, Vec<*const f32>)> = const { std::cell::Cell::new((Vec::new(), Vec::new())) };
}

/// The first `n` values of `bias` (zeros without one), zero past them up
/// to whole panels of `nr`: what a tile's columns add.
pub(crate) fn padded_bias(bias: Option<&[f32]>, n: usize, nr: usize) -> Vec<f32> {
    let mut padded = vec![0f32; n.div_ceil(nr) * nr];
    if let Some(b) = bias {
        padded[..n].copy_from_slice(&b[..n]);
    }
    padded
}

/// One output pixel's sums into its channels, with the bias and the
/// activation: one match per row so the loops inside vectorise (inlined,
/// so that they take the vector width of the caller's code).
#[inline(always)]
pub(super) fn store(act: ConvActivation, sums: &[f32], bias: &[f32], out: &mut [f32]) {
    let sums = out.iter_mut().zip(sums).zip(bias);
    match act {
        ConvActivation::None => sums.for_each(|((o, a), b)| *o = a + b),
        ConvActivation::Relu => sums.for_each(|((o, a), b)| *o = (a + b).max(0.0)),
        ConvActivation::LeakyRelu(slope) => sums.for_each(|((o, a), b)| {
            let v = a + b;
            *o = if v >= 0.0 { v } else { slope * v };
        }),
        _ => sums.for_each(|((o, a), b)| *o = conv_activate(act, a + b)),
    }
}
