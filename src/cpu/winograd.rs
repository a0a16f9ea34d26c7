//! 3×3 stride-1 convolutions by Winograd's minimal filtering F(2×2, 3×3)
//! (Lavin & Gray, 2016), a third fast path beside `cpu::conv_indirect`.
//! Each 2×2 block of outputs ("tile") reads a 4×4 window of the input;
//! transformed (`Bᵀ d B`), the window's 16 values meet the transformed
//! weight (`G g Gᵀ`, once per plan) in 16 elementwise products summed over
//! the input channels, that is 16 GEMMs of tiles × cin by cin × cout on the
//! register-tiled micro-kernels of `cpu::gemm`. The output transform
//! (`Aᵀ m A`) then gives the 4 outputs. That is 16 multiplies for 4
//! outputs instead of 36, each channel pair: 2.25 times fewer. The
//! transforms only add and halve, so the results differ from the direct
//! sum by rounding (`tests/reference.rs` holds every instruction set to
//! `conv2d::conv2d_reference`). Whether a plan takes this path is
//! `PlanOptions::cpu_winograd`.

use std::cell::RefCell;
use std::ops::Range;

use rayon::prelude::*;

use super::conv2d::conv_activate;
use super::conv_indirect::{panel_groups, Output};
use super::gemm::{pack, tile, Isa};
use crate::ops::{Conv2d, ConvActivation};

/// Whether `op` can run here: ungrouped, 3 × 3, stride 1, at least 8
/// channels in and out (any padding).
pub fn applies(op: &Conv2d) -> bool {
    op.groups == 1 && op.kernel == [3, 3] && op.stride == [1, 1] && op.cin >= 8 && op.cout >= 8
}

/// Whether `op` is faster here than on `cpu::conv_indirect`: the
/// transforms cost in proportion to the channels in and out, the products
/// to the two multiplied, so they pay from 64 in and 32 out (measured on
/// the detector, `docs/PERFORMANCE.md`: 32 → 32 ran 15 % slower).
pub fn pays(op: &Conv2d) -> bool {
    applies(op) && op.cin >= 64 && op.cout >= 32
}

/// `G`: a 3-tap filter to its 4 transformed taps.
const G: [[f64; 3]; 4] = [
    [1.0, 0.0, 0.0],
    [0.5, 0.5, 0.5],
    [0.5, -0.5, 0.5],
    [0.0, 0.0, 1.0],
];

/// The weight `[cout, 3, 3, cin]` transformed (`G g Gᵀ`, summed in f64)
/// into 16 matrices `[cout, cin]`, each packed into panels for `isa`
/// (`cpu::gemm::pack`), one after another.
pub fn transform_weight(w: &[f32], cout: usize, cin: usize, isa: Isa) -> Vec<f32> {
    assert_eq!(w.len(), cout * 9 * cin, "a 3×3 weight is cout · 9 · cin long");
    let mut u = vec![0f32; 16 * cout * cin];
    for co in 0..cout {
        for ci in 0..cin {
            let g = |ky: usize, kx: usize| f64::from(w[((co * 3 + ky) * 3 + kx) * cin + ci]);
            for (a, ga) in G.iter().enumerate() {
                for (b, gb) in G.iter().enumerate() {
                    let mut s = 0f64;
                    for (ky, wa) in ga.iter().enumerate() {
                        for (kx, wb) in gb.iter().enumerate() {
                            s += wa * wb * g(ky, kx);
                        }
                    }
                    u[((a * 4 + b) * cout + co) * cin + ci] = s as f32;
                }
            }
        }
    }
    let nr = isa.tile().1;
    u.chunks_exact(cout * cin)
        .flat_map(|m| pack(m, cout, cin, nr))
        .collect()
}

/// `y = act(conv(x, w) + bias)` on `isa` (which must be [`Isa::available`]),
/// the weight transformed here: for tests and one-off calls; plans
/// transform it once ([`transform_weight`]).
///
/// # Panics
/// When `op` does not [`applies`], or as [`conv2d_winograd_packed`].
pub fn conv2d_winograd(
    op: &Conv2d,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
    isa: Isa,
) {
    let u = transform_weight(w, op.cout, op.cin, isa);
    conv2d_winograd_packed(op, x, (isa, &u), bias, y);
}

thread_local! {
    /// A block's transformed inputs and its sums, kept between calls.
    static SCRATCH: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// As [`conv2d_winograd`], `u` the weight transformed for `isa`.
///
/// # Panics
/// When `op` does not [`applies`], this CPU lacks `isa`, `u` is not
/// transformed for it, or a slice is shorter than the op's shapes say.
pub fn conv2d_winograd_packed(
    op: &Conv2d,
    x: &[f32],
    (isa, u): (Isa, &[f32]),
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    assert!(applies(op), "not a 3×3 stride-1 ungrouped convolution");
    assert!(isa.available(), "this CPU lacks {isa:?}");
    let (mr, nr) = isa.tile();
    let panels = op.cout.div_ceil(nr);
    assert_eq!(u.len(), 16 * panels * op.cin * nr, "u is not for {isa:?}");
    let [oh, ow] = op.out_size();
    let grid = [oh.div_ceil(2), ow.div_ceil(2)];
    let tiles = op.batch * grid[0] * grid[1];
    assert!(x.len() >= op.batch * op.height * op.width * op.cin);
    if tiles == 0 {
        return;
    }
    let mut padded_bias = vec![0f32; panels * nr];
    if let Some(b) = bias {
        padded_bias[..op.cout].copy_from_slice(&b[..op.cout]);
    }
    let job = Job {
        op,
        x,
        u,
        bias: &padded_bias,
        zeros: vec![0f32; op.cin],
        size: [oh, ow],
        grid,
    };
    let out = Output::new(&mut y[..op.batch * oh * ow * op.cout]);
    let block = block_tiles(op.cin, mr);
    let blocks = tiles.div_ceil(block);
    let [groups, per_group] = panel_groups(blocks, panels);
    (0..groups * blocks).into_par_iter().for_each(|j| {
        let (g, b) = (j / blocks, j % blocks);
        let count = block.min(tiles - b * block);
        let panels = g * per_group..((g + 1) * per_group).min(panels);
        SCRATCH.with(|cell| {
            let (v, m) = &mut *cell.borrow_mut();
            // SAFETY: job j writes only its tiles' pixels in its group's
            // panels, which no other job writes.
            unsafe { run_block(isa, &job, [b * block, count], panels, out, (v, m)) };
        });
    });
}

/// Tiles per block: the block's transformed inputs (16 · tiles · cin
/// values) stay within 256 KiB, in the L2 cache while every panel of the
/// weight passes over them; whole micro-kernel tiles, at most 16.
fn block_tiles(cin: usize, mr: usize) -> usize {
    ((4096 / cin.max(1)) / mr * mr).clamp(mr, 16 * mr)
}

/// What every block reads.
struct Job<'a> {
    op: &'a Conv2d,
    x: &'a [f32],
    u: &'a [f32],
    /// The bias, zero past `cout` up to whole panels.
    bias: &'a [f32],
    zeros: Vec<f32>,
    size: [usize; 2],
    /// Tiles down and across one image.
    grid: [usize; 2],
}

impl Job<'_> {
    /// Tile `t`'s (image, first output row, first output column).
    fn tile_origin(&self, t: usize) -> [usize; 3] {
        let [th, tw] = self.grid;
        [t / (th * tw), 2 * (t % (th * tw) / tw), 2 * (t % tw)]
    }

    /// The `cin` inputs at `(iy, ix)` of image `b`, zeros outside it.
    fn pixel(&self, b: usize, iy: isize, ix: isize) -> &[f32] {
        let op = self.op;
        let inside = (0..op.height as isize).contains(&iy) && (0..op.width as isize).contains(&ix);
        if !inside {
            return &self.zeros;
        }
        let at = ((b * op.height + iy as usize) * op.width + ix as usize) * op.cin;
        &self.x[at..at + op.cin]
    }

    /// Tile `t`'s 4 × 4 input window, row-major.
    fn window(&self, t: usize) -> [&[f32]; 16] {
        let [b, oy, ox] = self.tile_origin(t);
        let iy = oy as isize - self.op.pad[0] as isize;
        let ix = ox as isize - self.op.pad[1] as isize;
        std::array::from_fn(|k| self.pixel(b, iy + (k / 4) as isize, ix + (k % 4) as isize))
    }
}

/// The block of `count` tiles from `first`, in the weight's `panels`:
/// the inputs transformed into `v`; then each of the 16 products, panel by
/// panel, over all the block's tiles (so that the panel of the weight
/// stays in the L1 cache while they pass), its sums kept in `m`; then the
/// output transform, tile by tile.
///
/// # Safety
/// No other live slice covers those tiles' pixels in those panels of `out`.
unsafe fn run_block(
    isa: Isa,
    job: &Job,
    [first, count]: [usize; 2],
    panels: Range<usize>,
    out: Output,
    (v, m): (&mut Vec<f32>, &mut Vec<f32>),
) {
    let (mr, nr) = isa.tile();
    let cin = job.op.cin;
    v.resize(16 * count * cin, 0.0);
    for r in 0..count {
        transform_input(&job.window(first + r), v, [r, count, cin]);
    }
    let slab = job.op.cout.div_ceil(nr) * cin * nr;
    // `m`: `[16][count][panels · NR]`.
    let width = panels.len() * nr;
    m.resize(16 * count * width, 0.0);
    let mut acc = [0f32; 256];
    for xi in 0..16 {
        for (pi, panel) in panels.clone().enumerate() {
            let w = &job.u[xi * slab + panel * cin * nr..][..cin * nr];
            for g0 in (0..count).step_by(mr) {
                let mut rows = [std::ptr::null::<f32>(); 8];
                for (r, p) in rows[..mr].iter_mut().enumerate() {
                    *p = v[(xi * count + (g0 + r).min(count - 1)) * cin..].as_ptr();
                }
                // SAFETY: every row pointer starts `cin` values of `v`.
                unsafe { tile(isa, &rows[..mr], w, cin, &mut acc) };
                for (r, sums) in acc.chunks_exact(nr).take(mr.min(count - g0)).enumerate() {
                    let at = (xi * count + g0 + r) * width + pi * nr;
                    m[at..at + nr].copy_from_slice(sums);
                }
            }
        }
    }
    for r in 0..count {
        for (pi, panel) in panels.clone().enumerate() {
            let at = [r * width + pi * nr, count * width];
            // SAFETY: this job's tiles and panels (the caller's promise).
            unsafe { store_tile(job, m, at, [first + r, panel], nr, out) };
        }
    }
}

super::wide_fn! {
    /// `Bᵀ d B` of one window (16 slices of `cin`) into row `r` of each of
    /// the 16 matrices `[rows][cin]` of `v`.
    fn transform_input(d: &[&[f32]; 16], v: &mut [f32], shape: [usize; 3]) {
        let [r, rows, cin] = shape;
        let mut c = 0;
        while c + 8 <= cin {
            transform_lanes::<8>(d, v, [r, rows, cin], c);
            c += 8;
        }
        while c < cin {
            transform_lanes::<1>(d, v, [r, rows, cin], c);
            c += 1;
        }
    }
}

/// [`transform_input`] for channels `c..c + L`: plain loops over fixed
/// lanes, which the compiler turns into vector adds.
#[inline(always)]
fn transform_lanes<const L: usize>(
    d: &[&[f32]; 16],
    v: &mut [f32],
    [r, rows, cin]: [usize; 3],
    c: usize,
) {
    let mut x = [[0f32; L]; 16];
    for (k, lanes) in x.iter_mut().enumerate() {
        lanes.copy_from_slice(&d[k][c..c + L]);
    }
    // Down the columns first (Bᵀ d), then across the rows (· B).
    let mut e = [[0f32; L]; 16];
    for j in 0..4 {
        for l in 0..L {
            let (d0, d1, d2, d3) = (x[j][l], x[4 + j][l], x[8 + j][l], x[12 + j][l]);
            e[j][l] = d0 - d2;
            e[4 + j][l] = d1 + d2;
            e[8 + j][l] = d2 - d1;
            e[12 + j][l] = d1 - d3;
        }
    }
    for i in (0..16).step_by(4) {
        for l in 0..L {
            let (e0, e1, e2, e3) = (e[i][l], e[i + 1][l], e[i + 2][l], e[i + 3][l]);
            x[i][l] = e0 - e2;
            x[i + 1][l] = e1 + e2;
            x[i + 2][l] = e2 - e1;
            x[i + 3][l] = e1 - e3;
        }
    }
    for (xi, lanes) in x.iter().enumerate() {
        let at = (xi * rows + r) * cin + c;
        v[at..at + L].copy_from_slice(lanes);
    }
}

/// `Aᵀ m A` of the 16 sums of tile `t` in `panel` (`NR` lanes each, the
/// first at `at`, `stride` apart in `m`), plus the bias and the
/// activation, into its outputs: 2 × 2 pixels, fewer at the map's far edges.
///
/// # Safety
/// No other live slice covers those pixels' channels in `panel`.
unsafe fn store_tile(
    job: &Job,
    m: &[f32],
    [at, stride]: [usize; 2],
    [t, panel]: [usize; 2],
    nr: usize,
    out: Output,
) {
    let cout = job.op.cout;
    let [oh, ow] = job.size;
    let [b, oy, ox] = job.tile_origin(t);
    let width = nr.min(cout - panel * nr);
    let mut y = [[0f32; 32]; 4];
    output_transform(m, [at, stride], &mut y, nr);
    let bias = &job.bias[panel * nr..panel * nr + width];
    for (k, lanes) in y.iter().enumerate() {
        let (py, px) = (oy + k / 2, ox + k % 2);
        if py < oh && px < ow {
            // SAFETY: this job's pixel and panel (the caller's promise).
            let cells = unsafe { out.cells((b * oh + py) * ow + px, cout, panel * nr, width) };
            store(job.op.act, &lanes[..width], bias, cells);
        }
    }
}

super::wide_fn! {
    /// The 2 × 2 outputs (`Aᵀ m A`) of 16 sums of `nr` (16 or 32) lanes,
    /// the first at `at`, `stride` apart in `m`.
    fn output_transform(m: &[f32], at: [usize; 2], y: &mut [[f32; 32]; 4], nr: usize) {
        if nr == 16 {
            output_lanes::<16>(m, at, y);
        } else {
            output_lanes::<32>(m, at, y);
        }
    }
}

/// [`output_transform`] for `L` lanes.
#[inline(always)]
fn output_lanes<const L: usize>(m: &[f32], [at, stride]: [usize; 2], y: &mut [[f32; 32]; 4]) {
    let mut t = [[0f32; L]; 16];
    for (xi, lanes) in t.iter_mut().enumerate() {
        lanes.copy_from_slice(&m[at + xi * stride..at + xi * stride + L]);
    }
    // Down the columns first (Aᵀ m), then across the rows (· A).
    let mut s = [[0f32; L]; 8];
    for j in 0..4 {
        for l in 0..L {
            let (m0, m1, m2, m3) = (t[j][l], t[4 + j][l], t[8 + j][l], t[12 + j][l]);
            s[j][l] = m0 + m1 + m2;
            s[4 + j][l] = m1 - m2 - m3;
        }
    }
    for (i, row) in [0, 4].into_iter().enumerate() {
        for l in 0..L {
            let (s0, s1, s2, s3) = (s[row][l], s[row + 1][l], s[row + 2][l], s[row + 3][l]);
            y[2 * i][l] = s0 + s1 + s2;
            y[2 * i + 1][l] = s1 - s2 - s3;
        }
    }
}

/// One pixel's channels with the bias and the activation, one match per
/// pixel so the loops inside vectorise.
fn store(act: ConvActivation, sums: &[f32], bias: &[f32], out: &mut [f32]) {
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
