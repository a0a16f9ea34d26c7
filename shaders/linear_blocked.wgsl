// Linear layer, register-blocked: each invocation computes a 4×4 block of
// y = act(x · wᵀ + bias) + residual straight from storage, with no
// workgroup memory and no barriers (what software adapters such as lavapipe
// run fastest).

// (Bindings, load_w and store: linear_common.wgsl; the folded LayerNorm:
// linear_norm.wgsl.)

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
    // The folded LayerNorm's shifts and sums (linear_norm.wgsl).
    let h0 = norm_shift(x0);
    let h1 = norm_shift(x1);
    let h2 = norm_shift(x2);
    let h3 = norm_shift(x3);
    var s = array<vec4<f32>, 8>();
    for (var kk = 0u; kk < k4; kk++) {
        let a0 = x[x0 + kk] - h0;
        let a1 = x[x1 + kk] - h1;
        let a2 = x[x2 + kk] - h2;
        let a3 = x[x3 + kk] - h3;
        if (NORM) {
            s[0] += a0;
            s[1] += a0 * a0;
            s[2] += a1;
            s[3] += a1 * a1;
            s[4] += a2;
            s[5] += a2 * a2;
            s[6] += a3;
            s[7] += a3 * a3;
        }
        let b0 = vec4<Arith>(load_w(w0 + kk));
        let b1 = vec4<Arith>(load_w(w1 + kk));
        let b2 = vec4<Arith>(load_w(w2 + kk));
        let b3 = vec4<Arith>(load_w(w3 + kk));
        c0 += dots4(vec4<Arith>(a0), b0, b1, b2, b3);
        c1 += dots4(vec4<Arith>(a1), b0, b1, b2, b3);
        c2 += dots4(vec4<Arith>(a2), b0, b1, b2, b3);
        c3 += dots4(vec4<Arith>(a3), b0, b1, b2, b3);
    }
    if (NORM) {
        c0 = norm_apply4(c0, norm_stats(s[0], s[1]), n0);
        c1 = norm_apply4(c1, norm_stats(s[2], s[3]), n0);
        c2 = norm_apply4(c2, norm_stats(s[4], s[5]), n0);
        c3 = norm_apply4(c3, norm_stats(s[6], s[7]), n0);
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
