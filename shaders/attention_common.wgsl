// What the three attention kernels share: where a head's q, k and v lie in
// the fused qkv rows, and the online softmax (a running max subtracted
// before every exp, so that the result equals softmax(q·kᵀ/√dh)·v without a
// row of scores). Offsets are in the kernel's own units (f32 or vec4).

// Masked scores: exp(NEG_INF - m) is 0 for any finite running max m.
const NEG_INF: f32 = -3.0e38;

struct HeadOffsets {
    // This query's q, and key / value row 0 of the head.
    q: u32,
    k: u32,
    v: u32,
    // From one token's row to the next.
    stride: u32,
}

// Token `i`, head `h`, group `g` of `tokens` rows of `heads` heads of `dh` units.
fn head_offsets(g: u32, i: u32, h: u32, tokens: u32, heads: u32, dh: u32) -> HeadOffsets {
    let d = heads * dh;
    let stride = 3u * d;
    let base = g * tokens * stride;
    return HeadOffsets(base + i * stride + h * dh, base + d + h * dh, base + 2u * d + h * dh, stride);
}

// Where token `i`'s head `h` of output goes.
fn out_offset(g: u32, i: u32, h: u32, tokens: u32, heads: u32, dh: u32) -> u32 {
    return (g * tokens + i) * heads * dh + h * dh;
}

// The running max and the running sum of exp(score - max).
struct Online {
    m: f32,
    l: f32,
}

fn online_start() -> Online {
    return Online(NEG_INF, 0.0);
}

fn hmax(v: vec4<f32>) -> f32 {
    return max(max(v.x, v.y), max(v.z, v.w));
}

// Moves the running max up to `block_max`; returns the factor that rescales
// everything accumulated under the old max (the sum is rescaled here).
fn online_rescale(o: ptr<function, Online>, block_max: f32) -> f32 {
    let m = max((*o).m, block_max);
    let correction = exp((*o).m - m);
    (*o).m = m;
    (*o).l = (*o).l * correction;
    return correction;
}

// The weights of four scores under the running max, added to the sum.
fn online_weights(o: ptr<function, Online>, s: vec4<f32>) -> vec4<f32> {
    let w = exp(s - vec4<f32>((*o).m));
    (*o).l = (*o).l + w.x + w.y + w.z + w.w;
    return w;
}

// As online_weights, the scores where `ok` is false weighing exactly 0.
fn online_weights_masked(o: ptr<function, Online>, s: vec4<f32>, ok: vec4<bool>) -> vec4<f32> {
    let w = select(vec4<f32>(0.0), exp(s - vec4<f32>((*o).m)), ok);
    (*o).l = (*o).l + dot(w, vec4<f32>(1.0));
    return w;
}

// The weight of one score under the running max, added to the sum.
fn online_weight(o: ptr<function, Online>, s: f32) -> f32 {
    let w = exp(s - (*o).m);
    (*o).l = (*o).l + w;
    return w;
}
