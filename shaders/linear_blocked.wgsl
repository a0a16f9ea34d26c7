// Linear layer, register-blocked: each invocation computes a 4×4 block of
// y = act(x · wᵀ + bias) + residual straight from storage, with no
// workgroup memory and no barriers (what software adapters such as lavapipe
// run fastest).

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

// K is a multiple of 4 here (linear_small.wgsl serves the rest), so rows are vec4-aligned.
@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n0 = gid.x * 4u;
    let m0 = gid.y * 4u;
    if (m0 >= p.m || n0 >= p.n) {
        return;
    }
    let k4 = p.k / 4u;
    // Rows past the edge read the last row; their results are not stored.
    let x0 = min(m0, p.m - 1u) * k4;
    let x1 = min(m0 + 1u, p.m - 1u) * k4;
    let x2 = min(m0 + 2u, p.m - 1u) * k4;
    let x3 = min(m0 + 3u, p.m - 1u) * k4;
    let w0 = min(n0, p.n - 1u) * k4;
    let w1 = min(n0 + 1u, p.n - 1u) * k4;
    let w2 = min(n0 + 2u, p.n - 1u) * k4;
    let w3 = min(n0 + 3u, p.n - 1u) * k4;
    var c0 = vec4<f32>(0.0);
    var c1 = vec4<f32>(0.0);
    var c2 = vec4<f32>(0.0);
    var c3 = vec4<f32>(0.0);
    for (var kk = 0u; kk < k4; kk++) {
        let a0 = x[x0 + kk];
        let a1 = x[x1 + kk];
        let a2 = x[x2 + kk];
        let a3 = x[x3 + kk];
        let b0 = load_w(w0 + kk);
        let b1 = load_w(w1 + kk);
        let b2 = load_w(w2 + kk);
        let b3 = load_w(w3 + kk);
        c0 += vec4<f32>(dot(a0, b0), dot(a0, b1), dot(a0, b2), dot(a0, b3));
        c1 += vec4<f32>(dot(a1, b0), dot(a1, b1), dot(a1, b2), dot(a1, b3));
        c2 += vec4<f32>(dot(a2, b0), dot(a2, b1), dot(a2, b2), dot(a2, b3));
        c3 += vec4<f32>(dot(a3, b0), dot(a3, b1), dot(a3, b2), dot(a3, b3));
    }
    let rows = array<vec4<f32>, 4>(c0, c1, c2, c3);
    for (var i = 0u; i < 4u; i++) {
        let r = rows[i];
        store(m0 + i, n0, r.x);
        store(m0 + i, n0 + 1u, r.y);
        store(m0 + i, n0 + 2u, r.z);
        store(m0 + i, n0 + 3u, r.w);
    }
}
