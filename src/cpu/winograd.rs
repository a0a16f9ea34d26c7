//! 3×3 stride-1 convolutions by Winograd's minimal filtering F(m×m, 3×3)
//! (Lavin & Gray, 2016), a third fast path beside `cpu::conv_indirect`.
//! Each m × m block of outputs ("tile") reads an n × n window of the input
//! (n = m + 2); transformed (`Bᵀ d B`), the window's n² values meet the
//! transformed weight (`G g Gᵀ`, once per plan) in n² elementwise products
//! summed over the input channels, that is n² GEMMs of tiles × cin by
//! cin × cout on the register-tiled micro-kernels of `cpu::gemm`. The
//! output transform (`Aᵀ M A`) then gives the m² outputs. F(2×2) takes 16
//! multiplies for 4 outputs (2.25 times fewer than the direct sum's 36),
//! F(4×4) 36 for 16 (4 times fewer), at the price of larger constants in
//! its transforms, hence more rounding. `tests/reference.rs` holds both, on
//! every instruction set, to `conv2d::conv2d_reference`. Whether a plan
//! takes this path is `PlanOptions::cpu_winograd`; which tiling, [`choose`].

use std::cell::RefCell;
use std::ops::Range;

use rayon::prelude::*;

use super::conv_indirect::{padded_bias, panel_groups, store, Output};
use super::gemm::{pack, tile_into, Isa, Out};
use crate::ops::Conv2d;

/// F(m × m, 3 × 3): outputs per tile side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tiling {
    /// 2 × 2 outputs from 4 × 4 inputs; transforms that only add.
    F2,
    /// 4 × 4 outputs from 6 × 6 inputs.
    F4,
}

impl Tiling {
    /// The window's side, n.
    fn window(self) -> usize {
        match self {
            Tiling::F2 => 4,
            Tiling::F4 => 6,
        }
    }

    /// `G`, row by row: a 3-tap filter to its n transformed taps.
    fn g(self) -> &'static [[f64; 3]] {
        match self {
            Tiling::F2 => &<F2 as Points<2, 4>>::G,
            Tiling::F4 => &<F4 as Points<4, 6>>::G,
        }
    }
}

/// Whether `op` can run here: ungrouped, 3 × 3, stride 1, at least 8
/// channels in and out (any padding).
pub fn applies(op: &Conv2d) -> bool {
    op.groups == 1 && op.kernel == [3, 3] && op.stride == [1, 1] && op.cin >= 8 && op.cout >= 8
}

/// The tiling that is faster here than `cpu::conv_indirect`, if any
/// (measured layer by layer on the detector, `docs/PERFORMANCE.md`). The
/// transforms cost in proportion to the channels in and out, the products
/// to the two multiplied, so the transforms must be cheap beside the
/// products: F(4×4), whose transforms cost least per output, pays from
/// 32 channels in and out (16 → 16 ran 25 % slower), but wastes the part
/// of its last tiles past the map's edge, so it needs maps of at least
/// 24 × 24; below that F(2×2) pays from 64 in.
pub fn choose(op: &Conv2d) -> Option<Tiling> {
    let [oh, ow] = op.out_size();
    if !applies(op) || op.cout < 32 {
        return None;
    }
    match (oh.min(ow) >= 24, op.cin) {
        (true, 32..) => Some(Tiling::F4),
        (false, 64..) => Some(Tiling::F2),
        _ => None,
    }
}

/// The weight `[cout, 3, 3, cin]` transformed (`G g Gᵀ`, summed in f64)
/// into n² matrices `[cout, cin]`, each packed into panels for `isa`
/// (`cpu::gemm::pack`), one after another.
pub fn transform_weight(w: &[f32], [cout, cin]: [usize; 2], tiling: Tiling, isa: Isa) -> Vec<f32> {
    assert_eq!(
        w.len(),
        cout * 9 * cin,
        "a 3×3 weight is cout · 9 · cin long"
    );
    let g = tiling.g();
    let n = g.len();
    let mut u = vec![0f32; n * n * cout * cin];
    for co in 0..cout {
        for ci in 0..cin {
            let tap = |ky: usize, kx: usize| f64::from(w[((co * 3 + ky) * 3 + kx) * cin + ci]);
            for (a, ga) in g.iter().enumerate() {
                for (b, gb) in g.iter().enumerate() {
                    let mut s = 0f64;
                    for (ky, wa) in ga.iter().enumerate() {
                        for (kx, wb) in gb.iter().enumerate() {
                            s += wa * wb * tap(ky, kx);
                        }
                    }
                    u[((a * n + b) * cout + co) * cin + ci] = s as f32;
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
    (tiling, isa): (Tiling, Isa),
) {
    let u = transform_weight(w, [op.cout, op.cin], tiling, isa);
    conv2d_winograd_packed(op, x, (tiling, isa, &u), bias, y);
}

thread_local! {
    /// A block's transformed inputs and its sums, kept between calls.
    static SCRATCH: RefCell<(Vec<f32>, Vec<f32>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// As [`conv2d_winograd`], `u` the weight transformed for `tiling` and `isa`.
///
/// # Panics
/// When `op` does not [`applies`], this CPU lacks `isa`, `u` is not
/// transformed for them, or a slice is shorter than the op's shapes say.
pub fn conv2d_winograd_packed(
    op: &Conv2d,
    x: &[f32],
    (tiling, isa, u): (Tiling, Isa, &[f32]),
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    assert!(applies(op), "not a 3×3 stride-1 ungrouped convolution");
    assert!(isa.available(), "this CPU lacks {isa:?}");
    let (mr, nr) = isa.tile();
    let panels = op.cout.div_ceil(nr);
    let n = tiling.window();
    assert_eq!(
        u.len(),
        n * n * panels * op.cin * nr,
        "u is not for {tiling:?} {isa:?}"
    );
    let [oh, ow] = op.out_size();
    let side = n - 2;
    let grid = [oh.div_ceil(side), ow.div_ceil(side)];
    let tiles = op.batch * grid[0] * grid[1];
    assert!(x.len() >= op.batch * op.height * op.width * op.cin);
    if tiles == 0 {
        return;
    }
    let padded_bias = padded_bias(bias, op.cout, nr);
    let job = Job {
        op,
        x,
        u,
        bias: &padded_bias,
        zeros: vec![0f32; op.cin],
        size: [oh, ow],
        grid,
        side,
    };
    let out = Output::new(&mut y[..op.batch * oh * ow * op.cout]);
    let block = block_tiles(n * n * op.cin, mr);
    let blocks = tiles.div_ceil(block);
    let [groups, per_group] = panel_groups(blocks, panels);
    (0..groups * blocks).into_par_iter().for_each(|j| {
        let (g, b) = (j / blocks, j % blocks);
        let count = block.min(tiles - b * block);
        let panels = g * per_group..((g + 1) * per_group).min(panels);
        SCRATCH.with(|cell| {
            let scratch = &mut *cell.borrow_mut();
            let work = Block {
                first: b * block,
                count,
                panels,
            };
            // SAFETY: job j writes only its tiles' pixels in its group's
            // panels, which no other job writes.
            unsafe { run_block(tiling, isa, &job, work, out, scratch) };
        });
    });
}

/// Tiles per block: the block's transformed inputs (`per_tile` values a
/// tile) within 128 KiB, so that they, the block's sums and a panel of the
/// weight stay in the L2 cache while every panel passes over them (on the
/// detector 128 KiB ran 15 % faster than 256, and 64 no faster); whole
/// micro-kernel tiles, at least one and at most 16.
fn block_tiles(per_tile: usize, mr: usize) -> usize {
    ((32768 / per_tile.max(1)) / mr * mr).clamp(mr, 16 * mr)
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
    /// Outputs per tile side, m.
    side: usize,
}

impl Job<'_> {
    /// Tile `t`'s (image, first output row, first output column).
    fn tile_origin(&self, t: usize) -> [usize; 3] {
        let [th, tw] = self.grid;
        let m = self.side;
        [t / (th * tw), m * (t % (th * tw) / tw), m * (t % tw)]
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

    /// Tile `t`'s N × N input window, row by row.
    fn window<const N: usize>(&self, t: usize) -> [[&[f32]; N]; N] {
        let [b, oy, ox] = self.tile_origin(t);
        let iy = oy as isize - self.op.pad[0] as isize;
        let ix = ox as isize - self.op.pad[1] as isize;
        std::array::from_fn(|i| {
            std::array::from_fn(|j| self.pixel(b, iy + i as isize, ix + j as isize))
        })
    }
}

/// One job's share: `count` tiles from `first`, in the weight's `panels`.
struct Block {
    first: usize,
    count: usize,
    panels: Range<usize>,
}

super::wide_fn! {
    /// [`block`] at `tiling`'s sizes, compiled for the widest vectors
    /// this CPU has.
    ///
    /// # Safety
    /// As [`block`].
    unsafe fn run_block(
        tiling: Tiling,
        isa: Isa,
        job: &Job,
        work: Block,
        out: Output,
        scratch: &mut (Vec<f32>, Vec<f32>),
    ) {
        // SAFETY: the caller's promise.
        unsafe {
            match tiling {
                Tiling::F2 => block::<2, 4, F2>(isa, job, work, out, scratch),
                Tiling::F4 => block::<4, 6, F4>(isa, job, work, out, scratch),
            }
        }
    }
}

/// The block's inputs transformed into `v` (`[N²][count][cin]`); then
/// each of the N² products, panel by panel, over all the block's tiles
/// (the panel of the weight stays in the L1 cache while they pass), its
/// sums kept in `m` (`[N²][count][panels · NR]`); then the output
/// transform, tile by tile.
///
/// # Safety
/// No other live slice covers those tiles' pixels in those panels of `out`.
#[inline(always)]
unsafe fn block<const M: usize, const N: usize, P: Points<M, N>>(
    isa: Isa,
    job: &Job,
    Block {
        first,
        count,
        panels,
    }: Block,
    out: Output,
    (v, m): &mut (Vec<f32>, Vec<f32>),
) {
    let (mr, nr) = isa.tile();
    let cin = job.op.cin;
    v.resize(N * N * count * cin, 0.0);
    for r in 0..count {
        transform_input::<M, N, P>(&job.window::<N>(first + r), v, [r, count, cin]);
    }
    let slab = job.op.cout.div_ceil(nr) * cin * nr;
    let width = panels.len() * nr;
    m.resize(N * N * count * width, 0.0);
    let mut acc = [0f32; super::gemm::ACC];
    for xi in 0..N * N {
        for (pi, panel) in panels.clone().enumerate() {
            let w = &job.u[xi * slab + panel * cin * nr..][..cin * nr];
            for g0 in (0..count).step_by(mr) {
                let mut rows = [std::ptr::null::<f32>(); 8];
                for (r, p) in rows[..mr].iter_mut().enumerate() {
                    *p = v[(xi * count + (g0 + r).min(count - 1)) * cin..].as_ptr();
                }
                let at = &mut m[(xi * count + g0) * width + pi * nr..];
                let taken = mr.min(count - g0);
                assert!(at.len() >= (taken - 1) * width + nr);
                let out = Out::rows(at.as_mut_ptr(), width, taken);
                // SAFETY: every row pointer starts `cin` values of `v`; the
                // tile's rows of `m` hold `nr` values each (asserted).
                unsafe { tile_into(isa, &rows[..mr], w, cin, out, nr, &mut acc) };
            }
        }
    }
    for r in 0..count {
        for (pi, panel) in panels.clone().enumerate() {
            let at = [r * width + pi * nr, count * width];
            // SAFETY: this job's tiles and panels (the caller's promise).
            unsafe { store_tile::<M, N, P>(job, m, at, [first + r, panel], nr, out) };
        }
    }
}

/// A tiling's transforms, one dimension at a time (the 2-D ones apply
/// them down the columns, then across the rows).
trait Points<const M: usize, const N: usize> {
    /// `G`: a 3-tap filter to its N transformed taps.
    const G: [[f64; 3]; N];
    /// `Bᵀ d` for `L` lanes.
    fn input<const L: usize>(d: &[[f32; L]; N]) -> [[f32; L]; N];
    /// `Aᵀ m` for `L` lanes.
    fn output<const L: usize>(m: &[[f32; L]; N]) -> [[f32; L]; M];
}

/// F(2, 3) at the points 0, ±1 and ∞.
struct F2;

impl Points<2, 4> for F2 {
    const G: [[f64; 3]; 4] = [
        [1.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.5, -0.5, 0.5],
        [0.0, 0.0, 1.0],
    ];

    #[inline(always)]
    fn input<const L: usize>(d: &[[f32; L]; 4]) -> [[f32; L]; 4] {
        let mut t = [[0f32; L]; 4];
        for l in 0..L {
            t[0][l] = d[0][l] - d[2][l];
            t[1][l] = d[1][l] + d[2][l];
            t[2][l] = d[2][l] - d[1][l];
            t[3][l] = d[1][l] - d[3][l];
        }
        t
    }

    #[inline(always)]
    fn output<const L: usize>(m: &[[f32; L]; 4]) -> [[f32; L]; 2] {
        let mut y = [[0f32; L]; 2];
        for l in 0..L {
            y[0][l] = m[0][l] + m[1][l] + m[2][l];
            y[1][l] = m[1][l] - m[2][l] - m[3][l];
        }
        y
    }
}

/// F(4, 3) at the points 0, ±1, ±2 and ∞.
struct F4;

impl Points<4, 6> for F4 {
    const G: [[f64; 3]; 6] = [
        [1.0 / 4.0, 0.0, 0.0],
        [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
        [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
        [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
        [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
        [0.0, 0.0, 1.0],
    ];

    #[inline(always)]
    fn input<const L: usize>(d: &[[f32; L]; 6]) -> [[f32; L]; 6] {
        let mut t = [[0f32; L]; 6];
        for l in 0..L {
            let [d0, d1, d2, d3, d4, d5] = [d[0][l], d[1][l], d[2][l], d[3][l], d[4][l], d[5][l]];
            t[0][l] = 4.0 * d0 - 5.0 * d2 + d4;
            t[1][l] = (d3 + d4) - 4.0 * (d1 + d2);
            t[2][l] = (d4 - d3) + 4.0 * (d1 - d2);
            t[3][l] = (d4 - d2) + 2.0 * (d3 - d1);
            t[4][l] = (d4 - d2) - 2.0 * (d3 - d1);
            t[5][l] = 4.0 * d1 - 5.0 * d3 + d5;
        }
        t
    }

    #[inline(always)]
    fn output<const L: usize>(m: &[[f32; L]; 6]) -> [[f32; L]; 4] {
        let mut y = [[0f32; L]; 4];
        for l in 0..L {
            let [m0, m1, m2, m3, m4, m5] = [m[0][l], m[1][l], m[2][l], m[3][l], m[4][l], m[5][l]];
            let (a, b) = (m1 + m2, m1 - m2);
            let (c, d) = (m3 + m4, m3 - m4);
            y[0][l] = m0 + a + c;
            y[1][l] = b + 2.0 * d;
            y[2][l] = a + 4.0 * c;
            y[3][l] = b + 8.0 * d + m5;
        }
        y
    }
}

/// `Bᵀ d B` of one window (N × N slices of `cin`) into row `r` of each of
/// the N² matrices `[rows][cin]` of `v`.
#[inline(always)]
fn transform_input<const M: usize, const N: usize, P: Points<M, N>>(
    d: &[[&[f32]; N]; N],
    v: &mut [f32],
    shape: [usize; 3],
) {
    let cin = shape[2];
    let mut c = 0;
    // 32 lanes a step, then 16, 8 and 1: the wide steps are whole AVX-512
    // vectors (the detector's F(4×4) layers took 17 % less time with 16
    // lanes than with 8, and 7 % less again with 32, on AVX-512).
    while c + 32 <= cin {
        input_lanes::<M, N, P, 32>(d, v, shape, c);
        c += 32;
    }
    while c + 16 <= cin {
        input_lanes::<M, N, P, 16>(d, v, shape, c);
        c += 16;
    }
    while c + 8 <= cin {
        input_lanes::<M, N, P, 8>(d, v, shape, c);
        c += 8;
    }
    while c < cin {
        input_lanes::<M, N, P, 1>(d, v, shape, c);
        c += 1;
    }
}

/// [`transform_input`] for channels `c..c + L`: loops over fixed lanes,
/// which the compiler turns into vector arithmetic.
#[inline(always)]
fn input_lanes<const M: usize, const N: usize, P: Points<M, N>, const L: usize>(
    d: &[[&[f32]; N]; N],
    v: &mut [f32],
    [r, rows, cin]: [usize; 3],
    c: usize,
) {
    // Down the columns (Bᵀ d) ...
    let mut e = [[[0f32; L]; N]; N];
    for j in 0..N {
        let mut column = [[0f32; L]; N];
        for (i, lanes) in column.iter_mut().enumerate() {
            lanes.copy_from_slice(&d[i][j][c..c + L]);
        }
        for (i, lanes) in P::input(&column).iter().enumerate() {
            e[i][j] = *lanes;
        }
    }
    // ... then across the rows (· B).
    for (i, row) in e.iter().enumerate() {
        for (j, lanes) in P::input(row).iter().enumerate() {
            let at = (((i * N + j) * rows) + r) * cin + c;
            v[at..at + L].copy_from_slice(lanes);
        }
    }
}

/// `Aᵀ M A` of the N² sums of tile `t` in `panel` (`NR` lanes each, the
/// first at `at`, `stride` apart in `m`), plus the bias and the
/// activation, into its outputs: M × M pixels, fewer at the map's far edges.
///
/// # Safety
/// No other live slice covers those pixels' channels in `panel`.
#[inline(always)]
unsafe fn store_tile<const M: usize, const N: usize, P: Points<M, N>>(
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
    let bias = &job.bias[panel * nr..panel * nr + width];
    let first = (b * oh + oy) * ow + ox;
    let (rows, cols) = (M.min(oh - oy), M.min(ow - ox));
    // One branch per lane count, each inlined whole (a closure would not
    // be compiled for the caller's vector width).
    macro_rules! put {
        ($l:literal) => {{
            let y = output_lanes::<M, N, P, $l>(m, [at, stride]);
            for (i, row) in y.iter().enumerate().take(rows) {
                for lanes in row.iter().take(cols).enumerate() {
                    // SAFETY: this job's pixel and panel (the caller's promise).
                    let cells =
                        unsafe { out.cells(first + i * ow + lanes.0, cout, panel * nr, width) };
                    store(job.op.act, &lanes.1[..width], bias, cells);
                }
            }
        }};
    }
    match nr {
        16 => put!(16),
        32 => put!(32),
        _ => put!(48),
    }
}

/// The M × M outputs (`Aᵀ M A`) of N² sums of `L` lanes, the first at
/// `at`, `stride` apart in `m`.
#[inline(always)]
fn output_lanes<const M: usize, const N: usize, P: Points<M, N>, const L: usize>(
    m: &[f32],
    [at, stride]: [usize; 2],
) -> [[[f32; L]; M]; M] {
    // Down the columns (Aᵀ M) ...
    let mut s = [[[0f32; L]; N]; M];
    #[allow(clippy::needless_range_loop)] // j picks a column of m and of s
    for j in 0..N {
        let mut column = [[0f32; L]; N];
        for (i, lanes) in column.iter_mut().enumerate() {
            let from = at + (i * N + j) * stride;
            lanes.copy_from_slice(&m[from..from + L]);
        }
        for (i, lanes) in P::output(&column).iter().enumerate() {
            s[i][j] = *lanes;
        }
    }
    // ... then across the rows (· A).
    let mut y = [[[0f32; L]; M]; M];
    for (i, row) in s.iter().enumerate() {
        y[i] = P::output(row);
    }
    y
}
