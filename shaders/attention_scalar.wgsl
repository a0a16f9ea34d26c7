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
    let d = p.heads * dh;
    let stride = 3u * d;
    let base = g * p.tokens * stride;
    let qoff = base + i * stride + h * dh;
    let koff = base + d + h * dh;
    let voff = base + 2u * d + h * dh;
    var q: array<f32, MAX_HEAD_DIM>;
    var acc: array<f32, MAX_HEAD_DIM>;
    for (var c = 0u; c < dh; c++) {
        q[c] = qkv[qoff + c] * p.scale;
        acc[c] = 0.0;
    }
    var keys = p.tokens;
    if (p.causal == 1u) {
        keys = i + 1u;
    }
    var run_max = -3.0e38;
    var run_sum = 0.0;
    var j = 0u;
    for (; j + 4u <= keys; j += 4u) {
        let k0 = koff + j * stride;
        var s = vec4<f32>(0.0);
        for (var c = 0u; c < dh; c++) {
            let qc = q[c];
            s += qc * vec4<f32>(qkv[k0 + c], qkv[k0 + stride + c], qkv[k0 + 2u * stride + c], qkv[k0 + 3u * stride + c]);
        }
        let new_max = max(run_max, max(max(s.x, s.y), max(s.z, s.w)));
        let correction = exp(run_max - new_max);
        let w = exp(s - vec4<f32>(new_max));
        run_sum = run_sum * correction + w.x + w.y + w.z + w.w;
        let v0 = voff + j * stride;
        for (var c = 0u; c < dh; c++) {
            let v = vec4<f32>(qkv[v0 + c], qkv[v0 + stride + c], qkv[v0 + 2u * stride + c], qkv[v0 + 3u * stride + c]);
            acc[c] = acc[c] * correction + dot(w, v);
        }
        run_max = new_max;
    }
    for (; j < keys; j++) {
        let k0 = koff + j * stride;
        var s = 0.0;
        for (var c = 0u; c < dh; c++) {
            s += q[c] * qkv[k0 + c];
        }
        let new_max = max(run_max, s);
        let correction = exp(run_max - new_max);
        let w = exp(s - new_max);
        run_sum = run_sum * correction + w;
        let v0 = voff + j * stride;
        for (var c = 0u; c < dh; c++) {
            acc[c] = acc[c] * correction + w * qkv[v0 + c];
        }
        run_max = new_max;
    }
    let yoff = (g * p.tokens + i) * d + h * dh;
    let inv = 1.0 / run_sum;
    for (var c = 0u; c < dh; c++) {
        y[yoff + c] = acc[c] * inv;
    }
}
