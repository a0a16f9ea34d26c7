//! Depthwise convolution on the CPU (groups = cin = cout, MobileNet's 3×3
//! layers): the fast path beside `conv2d_reference`. Channels are the
//! innermost axis of both the image and the transposed `[kh·kw, C]`
//! weight, so each tap is one contiguous multiply-add over a vector of
//! channels. With AVX-512 or AVX2 the sums of four neighbouring output
//! pixels stay in registers over every tap (one weight load serves four
//! pixels); a channel count no vector divides ends on a vector that
//! overlaps the one before it (recomputing, not accumulating, so the
//! overlap is harmless). Pixels whose window leaves the image take only
//! their taps inside it; output rows are spread over the cores. A 1×1
//! depthwise convolution (a per-channel scale and shift) is one pass.
//! `tests/reference.rs` holds every instruction set to the reference.

use super::gemm::Isa;
use super::unary::conv_activate;
use crate::ops::{Conv2d, ConvActivation};

/// Whether [`depthwise`] computes `op`.
pub fn is_depthwise(op: &Conv2d) -> bool {
    op.groups > 1 && op.groups == op.cin && op.groups == op.cout
}

/// `y = act(depthwise(x, w) + bias)` on the widest vectors this CPU has.
///
/// # Panics
/// When `op` is not depthwise ([`is_depthwise`]) or a slice is shorter than
/// its shapes say (the graph checks every operand's length).
pub fn depthwise(op: &Conv2d, x: &[f32], w: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    depthwise_on(Isa::detect(), op, x, w, bias, y);
}

/// [`depthwise`] on `isa`'s vectors: 16 lanes for the AVX-512 tiles, 8 for
/// AVX2, the compiler's own elsewhere.
///
/// # Panics
/// As [`depthwise`], and when this CPU lacks `isa`.
pub fn depthwise_on(
    isa: Isa,
    op: &Conv2d,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    assert!(is_depthwise(op), "depthwise computes groups = cin = cout");
    assert!(isa.available(), "this CPU lacks {isa:?}");
    let [oh, ow] = op.out_size();
    let [kh, kw] = op.kernel;
    let c = op.cin;
    let n = op.batch * oh * ow * c;
    assert!(x.len() >= op.batch * op.height * op.width * c && w.len() >= c * kh * kw);
    assert!(y.len() >= n && bias.is_none_or(|b| b.len() >= c));
    if op.kernel == [1, 1] && op.stride == [1, 1] && op.pad == [0; 4] {
        return scale_shift(op.act, &x[..n], &w[..c], bias, &mut y[..n]);
    }
    // [C, kh, kw] → [kh·kw, C]: a tap's weights side by side.
    let mut taps = vec![0f32; kh * kw * c];
    for ch in 0..c {
        for t in 0..kh * kw {
            taps[t * c + ch] = w[ch * kh * kw + t];
        }
    }
    let row = ow * c;
    let work = op.batch * oh * row * kh * kw;
    let lanes = vector_row(isa, c);
    super::for_rows(&mut y[..op.batch * oh * row], row, work, |r, yr| {
        let (b, oy) = (r / oh, r % oh);
        match lanes {
            // SAFETY: the CPU has the lanes' instruction set (`vector_row`
            // checks), and the asserts above bound every index they reach.
            Some(f) => unsafe { f(&Window::of(op, x, (&taps, bias), [b, oy]), yr) },
            None => portable_row(op, x, &taps, bias, [b, oy], yr),
        }
    });
}

/// `y = act(x · w[ch] + bias[ch])` per channel: a 1×1 depthwise
/// convolution (the pose input's normalisation, 3 channels). The weights
/// are repeated over 16 pixels, so the compiler's vectors span whole
/// lines however few the channels (a loop per pixel ran 1 GFLOP/s).
fn scale_shift(act: ConvActivation, x: &[f32], w: &[f32], bias: Option<&[f32]>, y: &mut [f32]) {
    const PIXELS: usize = 16;
    let c = w.len();
    let line = c * PIXELS;
    let wl: Vec<f32> = w.iter().copied().cycle().take(line).collect();
    let bl: Vec<f32> = match bias {
        Some(b) => b.iter().copied().cycle().take(line).collect(),
        None => vec![0.0; line],
    };
    let mut ys = y.chunks_exact_mut(line);
    let mut xs = x.chunks_exact(line);
    for (yl, xl) in (&mut ys).zip(&mut xs) {
        for i in 0..line {
            yl[i] = xl[i] * wl[i] + bl[i];
        }
    }
    // The last pixels: a line's start, so channel i % c is weight i's.
    for ((d, &v), (&wv, &bv)) in ys
        .into_remainder()
        .iter_mut()
        .zip(xs.remainder())
        .zip(wl.iter().zip(&bl))
    {
        *d = v * wv + bv;
    }
    activate_in_place(act, y);
}

/// An output row's function on explicit vectors, where `isa` has them and
/// the channels fill at least one.
type VectorRow = unsafe fn(&Window, &mut [f32]);

fn vector_row(isa: Isa, c: usize) -> Option<VectorRow> {
    #[cfg(target_arch = "x86_64")]
    {
        use super::lanes::{F32x16, F32x8, Lanes};
        match isa {
            Isa::Avx512 | Isa::Avx512Half | Isa::Avx512Wide if c >= F32x16::N => {
                return Some(x86::row_avx512)
            }
            Isa::Avx512 | Isa::Avx512Half | Isa::Avx512Wide | Isa::Avx2 if c >= F32x8::N => {
                return Some(x86::row_avx2)
            }
            _ => {}
        }
    }
    let _ = (isa, c);
    None
}

/// What an output row's pixels read: one image's input, the transposed
/// taps, the bias, and the rows of taps inside the image.
pub(crate) struct Window<'a> {
    op: &'a Conv2d,
    /// Image b's input, `[H, W, C]`.
    x: &'a [f32],
    taps: &'a [f32],
    bias: Option<&'a [f32]>,
    /// The tap rows whose input row is inside the image.
    ky: std::ops::Range<usize>,
    /// The input row of tap row 0 (negative in the top padding).
    iy0: isize,
    /// Output columns whose window is inside the image across.
    inner: std::ops::Range<usize>,
}

impl<'a> Window<'a> {
    fn of(
        op: &'a Conv2d,
        x: &'a [f32],
        (taps, bias): (&'a [f32], Option<&'a [f32]>),
        [b, oy]: [usize; 2],
    ) -> Self {
        let [kh, kw] = op.kernel;
        let (h, w) = (op.height as isize, op.width as isize);
        let image = op.height * op.width * op.cin;
        let iy0 = (oy * op.stride[0]) as isize - op.pad[0] as isize;
        let inside = |v: isize, len: isize| (0..len).contains(&v);
        let ky = (0..kh).filter(|&k| inside(iy0 + k as isize, h));
        let ky = ky.clone().min().unwrap_or(0)..ky.max().map_or(0, |k| k + 1);
        let (sw, left) = (op.stride[1], op.pad[1] as isize);
        let first = (left as usize).div_ceil(sw).min(op.out_size()[1]);
        let fits = |ox: usize| (ox * sw) as isize - left + kw as isize <= w;
        let last = (first..op.out_size()[1]).take_while(|&o| fits(o)).count();
        Window {
            op,
            x: &x[b * image..(b + 1) * image],
            taps,
            bias,
            ky,
            iy0,
            inner: first..first + last,
        }
    }
}

super::wide_fn! {
    /// Output row `oy` of image `b` where no explicit vectors serve,
    /// compiled for the widest vectors this CPU has: each pixel's channels
    /// in blocks of 64, 32 or 16 whose sums stay in registers over every
    /// tap, then the activation over the pixel's channels.
    fn portable_row(
        op: &Conv2d,
        x: &[f32],
        taps: &[f32],
        bias: Option<&[f32]>,
        at: [usize; 2],
        y: &mut [f32],
    ) {
        let [b, oy] = at;
        let [kh, kw] = op.kernel;
        let [sh, sw] = op.stride;
        let c = op.cin;
        let (h, w) = (op.height as isize, op.width as isize);
        // Every tap's (input, weight) offset in a window wholly inside the
        // image, from the window's first input.
        let whole: Vec<(usize, usize)> = (0..kh * kw)
            .map(|t| (((t / kw) * op.width + t % kw) * c, t * c))
            .collect();
        let whole = &whole[..];
        let mut edge = Vec::with_capacity(kh * kw);
        // Signed: the padding reaches before the image.
        let iy0 = (oy * sh) as isize - op.pad[0] as isize;
        for (ox, out) in y.chunks_mut(c).enumerate() {
            let ix0 = (ox * sw) as isize - op.pad[1] as isize;
            let interior = iy0 >= 0 && ix0 >= 0 && iy0 + kh as isize <= h && ix0 + kw as isize <= w;
            let (base, inside) = if interior {
                (((b * op.height + iy0 as usize) * op.width + ix0 as usize) * c, whole)
            } else {
                edge.clear();
                for (t, &(_, wt)) in whole.iter().enumerate() {
                    let (iy, ix) = (iy0 + (t / kw) as isize, ix0 + (t % kw) as isize);
                    if (0..h).contains(&iy) && (0..w).contains(&ix) {
                        let at = ((b * op.height + iy as usize) * op.width + ix as usize) * c;
                        edge.push((at, wt));
                    }
                }
                (0, &edge[..])
            };
            // Wide blocks first: a block's lanes are independent chains of
            // adds, so 64 lanes keep four vectors in flight where 16 wait
            // on one (MoveNet's layers of 96 to 960 channels took a fifth
            // to a third less time than in blocks of 16).
            let mut c0 = 0;
            while c0 + 64 <= c {
                let block = &mut out[c0..c0 + 64];
                channel_block::<64>(x, taps, bias, (base, inside), c0, block);
                c0 += 64;
            }
            if c0 + 32 <= c {
                let block = &mut out[c0..c0 + 32];
                channel_block::<32>(x, taps, bias, (base, inside), c0, block);
                c0 += 32;
            }
            while c0 + 16 <= c {
                let block = &mut out[c0..c0 + 16];
                channel_block::<16>(x, taps, bias, (base, inside), c0, block);
                c0 += 16;
            }
            for ch in c0..c {
                channel_block::<1>(x, taps, bias, (base, inside), ch, &mut out[ch..ch + 1]);
            }
            activate_in_place(op.act, out);
        }
    }
}

/// Channels `c0..c0 + L` of one output pixel: the bias, then each tap of
/// `inside` (its input at `base` plus its offset), summed in `L` lanes
/// (registers, once inlined).
#[inline(always)]
fn channel_block<const L: usize>(
    x: &[f32],
    taps: &[f32],
    bias: Option<&[f32]>,
    (base, inside): (usize, &[(usize, usize)]),
    c0: usize,
    out: &mut [f32],
) {
    let mut acc = [0f32; L];
    if let Some(bv) = bias {
        acc.copy_from_slice(&bv[c0..c0 + L]);
    }
    for &(at, t) in inside {
        let at = base + at;
        let (xs, ws) = (&x[at + c0..at + c0 + L], &taps[t + c0..t + c0 + L]);
        for ((a, &xv), &wv) in acc.iter_mut().zip(xs).zip(ws) {
            *a += xv * wv;
        }
    }
    out.copy_from_slice(&acc);
}

/// `v = act(v)`, one match for the whole slice so that the loop inside
/// vectorises (inlined, so it takes the vector width of the caller's code).
#[inline(always)]
fn activate_in_place(act: ConvActivation, v: &mut [f32]) {
    match act {
        ConvActivation::None => {}
        ConvActivation::Relu => v.iter_mut().for_each(|o| *o = o.max(0.0)),
        ConvActivation::Relu6 => v.iter_mut().for_each(|o| *o = o.clamp(0.0, 6.0)),
        ConvActivation::LeakyRelu(s) => v.iter_mut().for_each(|o| {
            if *o < 0.0 {
                *o *= s;
            }
        }),
        _ => v.iter_mut().for_each(|o| *o = conv_activate(act, *o)),
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::super::lanes::{F32x16, F32x8, Lanes};
    use super::Window;
    use crate::ops::ConvActivation;

    /// An output row on 16 lanes.
    ///
    /// # Safety
    /// AVX-512F, AVX2 and FMA; the row has at least 16 channels; `y` is
    /// the row (`ow · C` values) of the window's image and output row.
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn row_avx512(g: &Window, y: &mut [f32]) {
        // SAFETY: the caller's promise.
        unsafe { row::<F32x16>(g, y) }
    }

    /// An output row on 8 lanes.
    ///
    /// # Safety
    /// As [`row_avx512`], with AVX2 and FMA and at least 8 channels.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn row_avx2(g: &Window, y: &mut [f32]) {
        // SAFETY: the caller's promise.
        unsafe { row::<F32x8>(g, y) }
    }

    /// Neighbouring pixels whose sums share each tap's weight load.
    const PIXELS: usize = 4;

    /// Every pixel of the row, each with all its channels before the next
    /// (its input pixels' channels are read whole, cache line by cache
    /// line): blocks of `L::N` from channel 0, the last one ending at the
    /// last channel (overlapping the one before it where `L::N` does not
    /// divide C).
    #[inline(always)]
    unsafe fn row<L: Lanes>(g: &Window, y: &mut [f32]) {
        let c = g.op.cin;
        let (ow, last) = (y.len() / c, c - L::N);
        let y = y.as_mut_ptr();
        let blocks = || (0..c).step_by(L::N).map(move |c0| c0.min(last));
        let mut ox = 0;
        // SAFETY (each call): pixel ox < ow of the row, channels
        // c0..c0 + N < C; `Window::of` made `inner` the pixels whose
        // windows are inside the image across, `ky` the rows inside.
        while ox < g.inner.start {
            blocks().for_each(|c0| unsafe { edge::<L>(g, ox, c0, y) });
            ox += 1;
        }
        while ox + PIXELS <= g.inner.end {
            blocks().for_each(|c0| unsafe { inner::<L, PIXELS>(g, ox, c0, y) });
            ox += PIXELS;
        }
        while ox < g.inner.end {
            blocks().for_each(|c0| unsafe { inner::<L, 1>(g, ox, c0, y) });
            ox += 1;
        }
        while ox < ow {
            blocks().for_each(|c0| unsafe { edge::<L>(g, ox, c0, y) });
            ox += 1;
        }
    }

    /// The bias of channels `c0..c0 + N`, or zeros.
    #[inline(always)]
    unsafe fn start<L: Lanes>(g: &Window, c0: usize) -> L {
        match g.bias {
            // SAFETY: the bias holds C values (asserted by `depthwise_on`).
            Some(b) => unsafe { L::load(b.as_ptr().add(c0)) },
            None => unsafe { L::splat(0.0) },
        }
    }

    /// `Q` pixels from `ox` whose windows lie inside the image across.
    #[inline(always)]
    unsafe fn inner<L: Lanes, const Q: usize>(g: &Window, ox: usize, c0: usize, y: *mut f32) {
        let op = g.op;
        let (c, kw, sw, left) = (op.cin, op.kernel[1], op.stride[1], op.pad[1]);
        let mut acc = [unsafe { start::<L>(g, c0) }; Q];
        for ky in g.ky.clone() {
            let iy = (g.iy0 + ky as isize) as usize;
            // SAFETY: row iy is inside the image (`ky`), and so is each
            // pixel's column ix with its channels c0..c0 + N.
            unsafe {
                let line = g.x.as_ptr().add(iy * op.width * c + c0);
                let wrow = g.taps.as_ptr().add(ky * kw * c + c0);
                for kx in 0..kw {
                    let wv = L::load(wrow.add(kx * c));
                    for (q, a) in acc.iter_mut().enumerate() {
                        let ix = (ox + q) * sw + kx - left;
                        *a = L::load(line.add(ix * c)).mul_add(wv, *a);
                    }
                }
            }
        }
        for (q, a) in acc.into_iter().enumerate() {
            // SAFETY: pixel ox + q of the row, channels c0..c0 + N.
            unsafe { store(op.act, a, y.add((ox + q) * c + c0)) };
        }
    }

    /// Pixel `ox`, whose window leaves the image across: its taps inside.
    #[inline(always)]
    unsafe fn edge<L: Lanes>(g: &Window, ox: usize, c0: usize, y: *mut f32) {
        let op = g.op;
        let (c, kw, sw, left) = (op.cin, op.kernel[1], op.stride[1], op.pad[1]);
        let mut a = unsafe { start::<L>(g, c0) };
        for ky in g.ky.clone() {
            let iy = (g.iy0 + ky as isize) as usize;
            for kx in 0..kw {
                let Some(ix) = (ox * sw + kx).checked_sub(left).filter(|&v| v < op.width) else {
                    continue;
                };
                // SAFETY: row iy and column ix are inside the image.
                unsafe {
                    let xv = L::load(g.x.as_ptr().add((iy * op.width + ix) * c + c0));
                    a = xv.mul_add(L::load(g.taps.as_ptr().add((ky * kw + kx) * c + c0)), a);
                }
            }
        }
        // SAFETY: pixel ox of the row, channels c0..c0 + N.
        unsafe { store(op.act, a, y.add(ox * c + c0)) };
    }

    /// The sums through the activation to `at` (N values), each as
    /// `reference::conv2d::conv_activate` computes it.
    #[inline(always)]
    unsafe fn store<L: Lanes>(act: ConvActivation, a: L, at: *mut f32) {
        // SAFETY: `at` starts N writable values (the caller's promise).
        unsafe {
            let zero = L::splat(0.0);
            let v = match act {
                ConvActivation::None => a,
                // maxps gives its second operand for a NaN: 0, as `f32::max`.
                ConvActivation::Relu => a.max(zero),
                // The sum second: a NaN passes both, as `f32::clamp`.
                ConvActivation::Relu6 => L::splat(6.0).min(zero.max(a)),
                ConvActivation::LeakyRelu(s) if (0.0..=1.0).contains(&s) => {
                    a.max(a.mul(L::splat(s)))
                }
                _ => {
                    a.store(at);
                    let out = std::slice::from_raw_parts_mut(at, L::N);
                    out.iter_mut()
                        .for_each(|v| *v = super::conv_activate(act, *v));
                    return;
                }
            };
            v.store(at);
        }
    }
}
