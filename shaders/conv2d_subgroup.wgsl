// 2-D convolution as an implicit GEMM for 8-lane subgroups (llvmpipe),
// as linear_subgroup.wgsl is for the linear layer: each invocation computes
// 2 output pixels × 8 output channels; per step it gathers its two pixels'
// input vec4 and one filter vec4 (the channel its lane number names), and
// the subgroup's 8 filter vec4 reach every lane through subgroupBroadcast:
// 3 gathers per 16 dot products instead of conv2d_blocked's 8. Pixels come
// from the invocation index alone, so the tile is covered however the
// adapter forms subgroups. cin is a multiple of 4 and groups = 1.

// (Bindings and helpers: conv2d_common.wgsl; the 2×8 step and store:
// subgroup_2x8.wgsl.)

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    // A workgroup: 128 pixels (two per invocation) × 8 channels.
    let m0 = wg.y * 128u;
    let n0 = wg.x * 8u;
    let c4 = p.cin / 4u;
    let row = p.kh * p.kw * c4;
    let pa = m0 + li;
    let pb = m0 + 64u + li;
    let oa = origin(pa);
    let ob = origin(pb);
    let wr = min(n0 + lane, p.cout - 1u) * row;
    var acc = Acc2x8();
    for (var ky = 0u; ky < p.kh; ky++) {
        for (var kx = 0u; kx < p.kw; kx++) {
            let ta = tap(oa, ky, kx);
            let tb = tap(ob, ky, kx);
            let sa = f32(ta.y);
            let sb = f32(tb.y);
            let wk = wr + (ky * p.kw + kx) * c4;
            for (var ci = 0u; ci < c4; ci++) {
                acc = step_2x8(acc, x[ta.x + ci] * sa, x[tb.x + ci] * sb, w[wk + ci]);
            }
        }
    }
    store_2x8(pa, pb, n0, acc);
}
