// A whole pre-norm encoder block per workgroup (one sequence each), for
// small models that are dispatch-bound: LN1 → q·k·v → attention → proj +
// residual → LN2 → fc1 + act → fc2 (+ act2) + residual, in one dispatch.
// Workgroup memory holds the normalised rows (`ns`, later the attention
// output) and the q·k·v rows (`hs`, later the MLP hidden rows); the residual
// stream after attention lives in `y` itself: every element of `y` is
// written and re-read by the same invocation, and rows other invocations
// wrote are read after a storage barrier. No private arrays, so nothing is
// spilled to memory on llvmpipe. Rows are read as vec4 (d, the MLP width
// and the head width are multiples of 4; weight offsets are in vec4s).

override FC2_ACT: bool = false;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

// In vec4s: 16 KiB.
const SHARED: u32 = 1024u;
var<workgroup> sh: array<vec4<f32>, SHARED>;

// LayerNorm of row `r` of the block's input (from x or y) into sh[ns + r·d].
fn norm_row(src_is_y: bool, base: u32, r: u32, g_at: u32, b_at: u32) {
    let d = p.d;
    let off = base + r * d;
    var sum = 0.0;
    for (var c = 0u; c < d; c++) {
        sum += select(x[off + c], y[off + c], src_is_y);
    }
    let mean = sum / f32(d);
    var sq = 0.0;
    for (var c = 0u; c < d; c++) {
        let v = select(x[off + c], y[off + c], src_is_y) - mean;
        sq += v * v;
    }
    let inv = 1.0 / sqrt(sq / f32(d) + p.eps);
    let d4 = d / 4u;
    for (var c = 0u; c < d4; c++) {
        let o = off + 4u * c;
        let v = select(
            vec4<f32>(x[o], x[o + 1u], x[o + 2u], x[o + 3u]),
            vec4<f32>(y[o], y[o + 1u], y[o + 2u], y[o + 3u]),
            src_is_y,
        );
        sh[r * d4 + c] = (v - mean) * inv * w[g_at + c] + w[b_at + c];
    }
}

// a · the 4 weight rows starting at vec4 `at`, `stride` vec4 apart.
fn dot4_rows(a: vec4<f32>, at: u32, stride: u32) -> vec4<f32> {
    return vec4<f32>(
        dot(a, w[at]),
        dot(a, w[at + stride]),
        dot(a, w[at + 2u * stride]),
        dot(a, w[at + 3u * stride]),
    );
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(
    @builtin(local_invocation_index) li: u32,
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let g = wg.x + wg.y * nwg.x;
    if (g >= p.groups) {
        return;
    }
    let t = p.tokens;
    let d = p.d;
    let d4 = d / 4u;
    let n3 = 3u * d;
    let n34 = n3 / 4u;
    let base = g * t * d;
    // vec4 offsets of the q·k·v (later MLP hidden) rows.
    let hs = t * d4;
    let lanes = WG_X;

    for (var r = li; r < t; r += lanes) {
        norm_row(false, base, r, p.o_norm1_g, p.o_norm1_b);
    }
    workgroupBarrier();

    // q·k·v: each invocation 4 output columns (one vec4) of a row.
    for (var r = 0u; r < t; r++) {
        for (var c4 = li; c4 < n34; c4 += lanes) {
            let c = 4u * c4;
            var s = w[p.o_qkv_b + c4];
            let w0 = p.o_qkv_w + c * d4;
            for (var k = 0u; k < d4; k++) {
                let a = sh[r * d4 + k];
                s += dot4_rows(a, w0 + k, d4);
            }
            sh[hs + r * n34 + c4] = s;
        }
    }
    workgroupBarrier();

    // Attention, one (head, query) pair per invocation; the output goes
    // where the normalised rows were (the q·k·v step no longer needs them).
    let dh4 = p.head_dim / 4u;
    for (var q = li; q < p.heads * t; q += lanes) {
        let h = q / t;
        let i = q % t;
        let qo = hs + i * n34 + h * dh4;
        let last = select(t - 1u, i, p.causal == 1u);
        var mx = -3.4e38;
        for (var j = 0u; j <= last; j++) {
            let ko = hs + j * n34 + d4 + h * dh4;
            var s = 0.0;
            for (var c = 0u; c < dh4; c++) {
                s += dot(sh[qo + c], sh[ko + c]);
            }
            mx = max(mx, s * p.scale);
        }
        let out = i * d4 + h * dh4;
        for (var c = 0u; c < dh4; c++) {
            sh[out + c] = vec4<f32>(0.0);
        }
        var l = 0.0;
        for (var j = 0u; j <= last; j++) {
            let ko = hs + j * n34 + d4 + h * dh4;
            let vo = hs + j * n34 + 2u * d4 + h * dh4;
            var s = 0.0;
            for (var c = 0u; c < dh4; c++) {
                s += dot(sh[qo + c], sh[ko + c]);
            }
            let e = exp(s * p.scale - mx);
            l += e;
            for (var c = 0u; c < dh4; c++) {
                sh[out + c] += e * sh[vo + c];
            }
        }
        let inv = 1.0 / l;
        for (var c = 0u; c < dh4; c++) {
            sh[out + c] *= inv;
        }
    }
    workgroupBarrier();

    for (var r = 0u; r < t; r++) {
        for (var c4 = li; c4 < d4; c4 += lanes) {
            let c = 4u * c4;
            var s = w[p.o_proj_b + c4];
            let w0 = p.o_proj_w + c * d4;
            for (var k = 0u; k < d4; k++) {
                let a = sh[r * d4 + k];
                s += dot4_rows(a, w0 + k, d4);
            }
            let o = base + r * d + c;
            y[o] = x[o] + s.x;
            y[o + 1u] = x[o + 1u] + s.y;
            y[o + 2u] = x[o + 2u] + s.z;
            y[o + 3u] = x[o + 3u] + s.w;
        }
    }
    storageBarrier();

    for (var r = li; r < t; r += lanes) {
        norm_row(true, base, r, p.o_norm2_g, p.o_norm2_b);
    }
    workgroupBarrier();

    let m4 = p.mlp / 4u;
    for (var r = 0u; r < t; r++) {
        for (var c4 = li; c4 < m4; c4 += lanes) {
            let c = 4u * c4;
            var s = w[p.o_fc1_b + c4];
            let w0 = p.o_fc1_w + c * d4;
            for (var k = 0u; k < d4; k++) {
                let a = sh[r * d4 + k];
                s += dot4_rows(a, w0 + k, d4);
            }
            sh[hs + r * m4 + c4] = vec4<f32>(activate(s.x), activate(s.y), activate(s.z), activate(s.w));
        }
    }
    workgroupBarrier();

    for (var r = 0u; r < t; r++) {
        for (var c4 = li; c4 < d4; c4 += lanes) {
            let c = 4u * c4;
            var s = w[p.o_fc2_b + c4];
            let w0 = p.o_fc2_w + c * m4;
            for (var k = 0u; k < m4; k++) {
                let a = sh[hs + r * m4 + k];
                s += dot4_rows(a, w0 + k, m4);
            }
            if (FC2_ACT) {
                s = vec4<f32>(activate(s.x), activate(s.y), activate(s.z), activate(s.w));
            }
            let o = base + r * d + c;
            y[o] += s.x;
            y[o + 1u] += s.y;
            y[o + 2u] += s.z;
            y[o + 3u] += s.w;
        }
    }
}
