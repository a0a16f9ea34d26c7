// 2-D convolution as an implicit GEMM for 8-lane subgroups (llvmpipe),
// as linear_subgroup.wgsl is for the linear layer: each invocation computes
// 2 output pixels × 8 output channels; per step it gathers its two pixels'
// input vec4 and one filter vec4 (the channel its lane number names), and
// the subgroup's 8 filter vec4 reach every lane through subgroupBroadcast:
// 3 gathers per 16 dot products instead of conv2d_blocked's 8. Pixels come
// from the invocation index alone, so the tile is covered however the
// adapter forms subgroups. cin is a multiple of 4 and groups = 1.

// (Bindings and helpers: conv2d_common.wgsl.)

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
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var b0 = vec4<f32>(0.0);
    var b1 = vec4<f32>(0.0);
    for (var ky = 0u; ky < p.kh; ky++) {
        for (var kx = 0u; kx < p.kw; kx++) {
            let ta = tap(oa, ky, kx);
            let tb = tap(ob, ky, kx);
            let sa = f32(ta.y);
            let sb = f32(tb.y);
            let wk = wr + (ky * p.kw + kx) * c4;
            for (var ci = 0u; ci < c4; ci++) {
                let u = x[ta.x + ci] * sa;
                let v = x[tb.x + ci] * sb;
                let own = w[wk + ci];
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
        }
    }
    store8(pa, n0, a0, a1);
    store8(pb, n0, b0, b1);
}
