// LayerNorm over the last axis (biased variance), one invocation per row:
// no barriers, two passes over the row (mean, then variance).

struct Params {
    rows: u32,
    width: u32,
    eps: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
@group(0) @binding(3) var<storage, read> beta: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = gid.x + gid.y * nwg.x * 64u;
    if (row >= p.rows) {
        return;
    }
    let off = row * p.width;
    let n = f32(p.width);
    var sum = 0.0;
    for (var c = 0u; c < p.width; c++) {
        sum += x[off + c];
    }
    let mean = sum / n;
    var sq = 0.0;
    for (var c = 0u; c < p.width; c++) {
        let v = x[off + c] - mean;
        sq += v * v;
    }
    let inv = 1.0 / sqrt(sq / n + p.eps);
    for (var c = 0u; c < p.width; c++) {
        y[off + c] = (x[off + c] - mean) * inv * gamma[c] + beta[c];
    }
}
