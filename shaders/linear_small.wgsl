// Linear layer, one output per invocation with scalar loads: for widths
// that are not a multiple of 4 (feature embeddings, heads, ensemble combine).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<storage, read> residual: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let row = gid.y;
    if (row >= p.m || col >= p.n) {
        return;
    }
    let xr = row * p.k;
    let wr = col * p.k;
    var s = 0.0;
    for (var kk = 0u; kk < p.k; kk++) {
        s += x[xr + kk] * w[wr + kk];
    }
    if (p.has_bias == 1u) {
        s += bias[col];
    }
    var r = 0.0;
    if (p.has_residual == 1u) {
        r = residual[row * p.n + col];
    }
    y[row * p.n + col] = activate(s) + r;
}
