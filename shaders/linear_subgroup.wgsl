// Linear layer for 8-lane subgroups (llvmpipe's 256-bit SIMD), where every
// storage load in a loop is a gather: each invocation loads its two x rows
// and one w row per step, and the 8 lanes of a subgroup hand their w rows to
// each other with subgroupBroadcast, so each invocation computes 2 rows × 8
// columns from 3 gathered vec4 instead of 8 per 4×4 block (linear_blocked).
// Rows come from the invocation index alone, so the tile is covered however
// the adapter groups invocations into subgroups; the w row an invocation
// loads is the one its lane number names, so a broadcast from lane j is
// always column n0 + j. Needs subgroups of exactly 8 (the plan checks).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<storage, read> residual: array<f32>;

// Weights are f32, or f16 pairs packed in u32s when the plan stores them so
// (W_F16, gpu::plan): `i` counts vec4s of f32 either way.
override W_F16: bool = false;

fn load_w(i: u32) -> vec4<f32> {
    if (W_F16) {
        let v = w[i / 2u];
        let h = select(v.xy, v.zw, (i & 1u) == 1u);
        return vec4<f32>(unpack2x16float(h.x), unpack2x16float(h.y));
    }
    return bitcast<vec4<f32>>(w[i]);
}

fn store(row: u32, col: u32, v: f32) {
    if (row < p.m && col < p.n) {
        var b = 0.0;
        if (p.has_bias == 1u) {
            b = bias[col];
        }
        var r = 0.0;
        if (p.has_residual == 1u) {
            r = residual[row * p.n + col];
        }
        y[row * p.n + col] = activate(v + b) + r;
    }
}

fn store8(row: u32, n0: u32, a: vec4<f32>, b: vec4<f32>) {
    store(row, n0, a.x);
    store(row, n0 + 1u, a.y);
    store(row, n0 + 2u, a.z);
    store(row, n0 + 3u, a.w);
    store(row, n0 + 4u, b.x);
    store(row, n0 + 5u, b.y);
    store(row, n0 + 6u, b.z);
    store(row, n0 + 7u, b.w);
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    // A workgroup: 128 rows (two per invocation) × 8 columns.
    let m0 = wg.y * 128u;
    let n0 = wg.x * 8u;
    let k4 = p.k / 4u;
    let ra = m0 + li;
    let rb = m0 + 64u + li;
    let xa = min(ra, p.m - 1u) * k4;
    let xb = min(rb, p.m - 1u) * k4;
    let wr = min(n0 + lane, p.n - 1u) * k4;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var b0 = vec4<f32>(0.0);
    var b1 = vec4<f32>(0.0);
    for (var kk = 0u; kk < k4; kk++) {
        let u = x[xa + kk];
        let v = x[xb + kk];
        let own = load_w(wr + kk);
        let w0 = subgroupBroadcast(own, 0u);
        let w1 = subgroupBroadcast(own, 1u);
        let w2 = subgroupBroadcast(own, 2u);
        let w3 = subgroupBroadcast(own, 3u);
        let w4 = subgroupBroadcast(own, 4u);
        let w5 = subgroupBroadcast(own, 5u);
        let w6 = subgroupBroadcast(own, 6u);
        let w7 = subgroupBroadcast(own, 7u);
        a0 += vec4<f32>(dot(u, w0), dot(u, w1), dot(u, w2), dot(u, w3));
        a1 += vec4<f32>(dot(u, w4), dot(u, w5), dot(u, w6), dot(u, w7));
        b0 += vec4<f32>(dot(v, w0), dot(v, w1), dot(v, w2), dot(v, w3));
        b1 += vec4<f32>(dot(v, w4), dot(v, w5), dot(v, w6), dot(v, w7));
    }
    store8(ra, n0, a0, a1);
    store8(rb, n0, b0, b1);
}
