// Multi-head attention, one invocation per (query, head, group), with the
// online softmax of attention_common.wgsl: memory per invocation is
// O(head_dim) whatever the token count.
//
// Keys go four at a time and head channels as vec4 (head_dim % 4 == 0;
// attention_scalar.wgsl takes the rest): besides speed, this keeps the loop
// count per invocation low, which lavapipe caps at 65535 (see gpu::plan).

// HEAD_VEC4 (the size of q and acc) is prepended per kernel: 32 (head_dim
// ≤ 128) for the generic one, head_dim / 4 exactly for the common widths.
// DH4, head_dim / 4, is set per pipeline: with constant loop bounds that
// cover whole arrays the compiler can unroll the channel loops and keep q
// and acc in registers (indexed by a runtime bound, llvmpipe keeps private
// arrays in memory).
override DH4: u32 = 1u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let h = gid.y;
    let g = gid.z;
    if (i >= p.tokens) {
        return;
    }
    let dh4 = DH4;
    let at = head_offsets(g, i, h, p.tokens, p.heads, dh4);
    let stride = at.stride;
    let koff = at.k;
    let voff = at.v;
    var q: array<vec4<f32>, HEAD_VEC4>;
    var acc: array<vec4<f32>, HEAD_VEC4>;
    for (var c = 0u; c < dh4; c++) {
        q[c] = qkv[at.q + c] * p.scale;
        acc[c] = vec4<f32>(0.0);
    }
    var keys = p.tokens;
    if (p.causal == 1u) {
        keys = i + 1u;
    }
    var o = online_start();
    var j = 0u;
    for (; j + 4u <= keys; j += 4u) {
        let k0 = koff + j * stride;
        var s = vec4<f32>(0.0);
        for (var c = 0u; c < dh4; c++) {
            let qc = q[c];
            s += vec4<f32>(
                dot(qc, qkv[k0 + c]),
                dot(qc, qkv[k0 + stride + c]),
                dot(qc, qkv[k0 + 2u * stride + c]),
                dot(qc, qkv[k0 + 3u * stride + c]),
            );
        }
        let correction = online_rescale(&o, hmax(s));
        let w = online_weights(&o, s);
        let v0 = voff + j * stride;
        for (var c = 0u; c < dh4; c++) {
            acc[c] = acc[c] * correction + w.x * qkv[v0 + c] + w.y * qkv[v0 + stride + c]
                + w.z * qkv[v0 + 2u * stride + c] + w.w * qkv[v0 + 3u * stride + c];
        }
    }
    for (; j < keys; j++) {
        let k0 = koff + j * stride;
        var s = 0.0;
        for (var c = 0u; c < dh4; c++) {
            s += dot(q[c], qkv[k0 + c]);
        }
        let correction = online_rescale(&o, s);
        let w = online_weight(&o, s);
        let v0 = voff + j * stride;
        for (var c = 0u; c < dh4; c++) {
            acc[c] = acc[c] * correction + w * qkv[v0 + c];
        }
    }
    let yoff = out_offset(g, i, h, p.tokens, p.heads, dh4);
    let inv = 1.0 / o.l;
    for (var c = 0u; c < dh4; c++) {
        y[yoff + c] = acc[c] * inv;
    }
}
