// Linear layer, one output per invocation with scalar loads: for widths
// that are not a multiple of 4 (feature embeddings, heads, ensemble combine).

struct Params {
    m: u32,
    k: u32,
    n: u32,
    act: u32,
    has_bias: u32,
    x_bstride: u32,
    w_bstride: u32,
    y_bstride: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    if (row >= p.m || col >= p.n) {
        return;
    }
    let xr = gid.z * p.x_bstride + row * p.k;
    let wr = gid.z * p.w_bstride + col * p.k;
    var s = 0.0;
    for (var kk = 0u; kk < p.k; kk++) {
        s += x[xr + kk] * w[wr + kk];
    }
    if (p.has_bias == 1u) {
        s += bias[col];
    }
    y[gid.z * p.y_bstride + row * p.n + col] = activate(p.act, s);
}
