// Softmax along rows, one invocation per row (rows are short: the
// detector's distance bins), max subtracted first.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WG_X;
    if (r >= p.rows) {
        return;
    }
    let base = r * p.width;
    var m = -3.4028235e38;
    for (var j = 0u; j < p.width; j++) {
        m = max(m, x[base + j]);
    }
    var sum = 0.0;
    for (var j = 0u; j < p.width; j++) {
        let e = exp(x[base + j] - m);
        y[base + j] = e;
        sum += e;
    }
    for (var j = 0u; j < p.width; j++) {
        y[base + j] = y[base + j] / sum;
    }
}
