// Shared by conv2d_blocked.wgsl and conv2d_subgroup.wgsl (prepended to
// each, after conv_act.wgsl): the bindings, the guarded store, and where
// an output pixel's window lies in the input.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

fn store(row: u32, col: u32, v: f32) {
    if (row < p.m && col < p.cout) {
        var b = 0.0;
        if (p.has_bias == 1u) {
            b = bias[col];
        }
        y[row * p.cout + col] = conv_act(v + b);
    }
}

// Window origin of output pixel `q` (clamped to the last pixel): the input
// row and column of its (0, 0) tap, signed, and its image's first row.
struct Origin {
    iy: i32,
    ix: i32,
    row0: u32,
}

fn origin(q: u32) -> Origin {
    let pix = min(q, p.m - 1u);
    let per = p.oh * p.ow;
    let b = pix / per;
    let r = pix % per;
    let oy = r / p.ow;
    let ox = r % p.ow;
    return Origin(
        i32(oy * p.sh) - i32(p.pad_top),
        i32(ox * p.sw) - i32(p.pad_left),
        b * p.height,
    );
}

// The vec4 index of tap (ky, kx)'s first channel for `o`, and whether it is inside.
fn tap(o: Origin, ky: u32, kx: u32) -> vec2<u32> {
    let iy = o.iy + i32(ky);
    let ix = o.ix + i32(kx);
    let inside = iy >= 0 && iy < i32(p.height) && ix >= 0 && ix < i32(p.width);
    let at = ((o.row0 + u32(max(iy, 0))) * p.width + u32(max(ix, 0))) * (p.cin / 4u);
    return vec2<u32>(select(0u, at, inside), select(0u, 1u, inside));
}

