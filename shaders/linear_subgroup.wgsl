// Linear layer for 8-lane subgroups (llvmpipe's 256-bit SIMD), where every
// storage load in a loop is a gather: each invocation loads its two x rows
// and one w row per step, and the 8 lanes of a subgroup hand their w rows to
// each other with subgroupBroadcast, so each invocation computes 2 rows × 8
// columns from 3 gathered vec4 instead of 8 per 4×4 block (linear_blocked).
// Rows come from the invocation index alone, so the tile is covered however
// the adapter groups invocations into subgroups; the w row an invocation
// loads is the one its lane number names, so a broadcast from lane j is
// always column n0 + j. Needs subgroups of exactly 8 (the plan checks).

// (Bindings, load_w and store: linear_common.wgsl; the folded LayerNorm:
// linear_norm.wgsl; the 2×8 step and store: subgroup_2x8.wgsl.)

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    // A workgroup: 2·WG_X rows (two per invocation) × 8 columns.
    let m0 = wg.y * 2u * WG_X;
    let n0 = wg.x * 8u;
    let k4 = p.k / 4u;
    let ra = m0 + li;
    let rb = m0 + WG_X + li;
    let xa = min(ra, p.m - 1u) * k4;
    let xb = min(rb, p.m - 1u) * k4;
    let wr = min(n0 + lane, p.n - 1u) * k4;
    var acc = Acc2x8();
    // The folded LayerNorm's shifts and sums (linear_norm.wgsl).
    let ha = norm_shift(xa);
    let hb = norm_shift(xb);
    var s1a = vec4<f32>(0.0);
    var s2a = vec4<f32>(0.0);
    var s1b = vec4<f32>(0.0);
    var s2b = vec4<f32>(0.0);
    for (var kk = 0u; kk < k4; kk++) {
        let u = x[xa + kk] - ha;
        let v = x[xb + kk] - hb;
        if (NORM) {
            s1a += u;
            s2a += u * u;
            s1b += v;
            s2b += v * v;
        }
        acc = step_2x8(acc, u, v, load_w(wr + kk));
    }
    if (NORM) {
        let sa = norm_stats(s1a, s2a);
        let sb = norm_stats(s1b, s2b);
        acc.a0 = norm_apply4(acc.a0, sa, n0);
        acc.a1 = norm_apply4(acc.a1, sa, n0 + 4u);
        acc.b0 = norm_apply4(acc.b0, sb, n0);
        acc.b1 = norm_apply4(acc.b1, sb, n0 + 4u);
    }
    store_2x8(ra, rb, n0, acc);
}
