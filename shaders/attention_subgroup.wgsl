// Multi-head attention for 8-lane subgroups (llvmpipe's 256-bit SIMD, where
// every storage load in a loop is a gather): the same online softmax as
// attention.wgsl, one invocation per (query, head, group), but keys go
// eight at a time and each lane loads only one of them (its k and v rows),
// handing them to the other seven with subgroupBroadcast: 2 gathered rows
// per 8 keys instead of 16. A broadcast from lane t is always key j + t,
// whatever queries the lanes hold.
//
// Broadcasts need uniform control flow, so no lane returns early and the
// key loop runs over all tokens: keys past the last token (and, causal,
// past the lane's own query) get weight 0. HEAD_VEC4 is prepended per
// kernel and DH4 equals it (constant bounds: q, acc and the loaded rows
// stay in registers). Needs subgroups of exactly 8 (the plan checks).

override DH4: u32 = 1u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let i = gid.x;
    let h = gid.y;
    let g = gid.z;
    let dh4 = DH4;
    let last = p.tokens - 1u;
    // Lanes past the last token compute a copy of it (the subgroup needs them).
    let at = head_offsets(g, min(i, last), h, p.tokens, p.heads, dh4);
    let stride = at.stride;
    let koff = at.k;
    let voff = at.v;
    var q: array<vec4<f32>, HEAD_VEC4>;
    var acc: array<vec4<f32>, HEAD_VEC4>;
    for (var c = 0u; c < dh4; c++) {
        q[c] = qkv[at.q + c] * p.scale;
        acc[c] = vec4<f32>(0.0);
    }
    // Keys j < limit count for this lane.
    var limit = p.tokens;
    if (p.causal == 1u) {
        limit = min(i + 1u, p.tokens);
    }
    var o = online_start();
    var kr: array<vec4<f32>, HEAD_VEC4>;
    var vr: array<vec4<f32>, HEAD_VEC4>;
    for (var j = 0u; j < p.tokens; j += 8u) {
        let own = min(j + lane, last) * stride;
        for (var c = 0u; c < dh4; c++) {
            kr[c] = qkv[koff + own + c];
            vr[c] = qkv[voff + own + c];
        }
        var s0 = vec4<f32>(0.0);
        var s1 = vec4<f32>(0.0);
        for (var c = 0u; c < dh4; c++) {
            let qc = q[c];
            let k = kr[c];
            s0 += vec4<f32>(
                dot(qc, subgroupBroadcast(k, 0u)),
                dot(qc, subgroupBroadcast(k, 1u)),
                dot(qc, subgroupBroadcast(k, 2u)),
                dot(qc, subgroupBroadcast(k, 3u)),
            );
            s1 += vec4<f32>(
                dot(qc, subgroupBroadcast(k, 4u)),
                dot(qc, subgroupBroadcast(k, 5u)),
                dot(qc, subgroupBroadcast(k, 6u)),
                dot(qc, subgroupBroadcast(k, 7u)),
            );
        }
        let t0 = vec4<u32>(j, j + 1u, j + 2u, j + 3u);
        let ok0 = t0 < vec4<u32>(limit);
        let ok1 = (t0 + vec4<u32>(4u)) < vec4<u32>(limit);
        s0 = select(vec4<f32>(NEG_INF), s0, ok0);
        s1 = select(vec4<f32>(NEG_INF), s1, ok1);
        let correction = online_rescale(&o, max(hmax(s0), hmax(s1)));
        let w0 = online_weights_masked(&o, s0, ok0);
        let w1 = online_weights_masked(&o, s1, ok1);
        for (var c = 0u; c < dh4; c++) {
            let v = vr[c];
            acc[c] = acc[c] * correction
                + w0.x * subgroupBroadcast(v, 0u) + w0.y * subgroupBroadcast(v, 1u)
                + w0.z * subgroupBroadcast(v, 2u) + w0.w * subgroupBroadcast(v, 3u)
                + w1.x * subgroupBroadcast(v, 4u) + w1.y * subgroupBroadcast(v, 5u)
                + w1.z * subgroupBroadcast(v, 6u) + w1.w * subgroupBroadcast(v, 7u);
        }
    }
    if (i < p.tokens) {
        let yoff = out_offset(g, i, h, p.tokens, p.heads, dh4);
        let inv = 1.0 / o.l;
        for (var c = 0u; c < dh4; c++) {
            y[yoff + c] = acc[c] * inv;
        }
    }
}
