// Multi-head attention for head widths that are not a multiple of 4: the
// same online softmax as attention.wgsl, with scalar channels.

const MAX_HEAD_DIM: u32 = 128u;
// head_dim, set per pipeline (constant loop bounds: see attention.wgsl).
override DH: u32 = 1u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let h = gid.y;
    let g = gid.z;
    if (i >= p.tokens) {
        return;
    }
    let dh = DH;
    let at = head_offsets(g, i, h, p.tokens, p.heads, dh);
    let stride = at.stride;
    let koff = at.k;
    let voff = at.v;
    var q: array<f32, MAX_HEAD_DIM>;
    var acc: array<f32, MAX_HEAD_DIM>;
    for (var c = 0u; c < dh; c++) {
        q[c] = qkv[at.q + c] * p.scale;
        acc[c] = 0.0;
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
        for (var c = 0u; c < dh; c++) {
            let qc = q[c];
            s += qc * vec4<f32>(qkv[k0 + c], qkv[k0 + stride + c], qkv[k0 + 2u * stride + c], qkv[k0 + 3u * stride + c]);
        }
        let correction = online_rescale(&o, hmax(s));
        let w = online_weights(&o, s);
        let v0 = voff + j * stride;
        for (var c = 0u; c < dh; c++) {
            let v = vec4<f32>(qkv[v0 + c], qkv[v0 + stride + c], qkv[v0 + 2u * stride + c], qkv[v0 + 3u * stride + c]);
            acc[c] = acc[c] * correction + dot(w, v);
        }
    }
    for (; j < keys; j++) {
        let k0 = koff + j * stride;
        var s = 0.0;
        for (var c = 0u; c < dh; c++) {
            s += q[c] * qkv[k0 + c];
        }
        let correction = online_rescale(&o, s);
        let w = online_weight(&o, s);
        let v0 = voff + j * stride;
        for (var c = 0u; c < dh; c++) {
            acc[c] = acc[c] * correction + w * qkv[v0 + c];
        }
    }
    let yoff = out_offset(g, i, h, p.tokens, p.heads, dh);
    let inv = 1.0 / o.l;
    for (var c = 0u; c < dh; c++) {
        y[yoff + c] = acc[c] * inv;
    }
}
