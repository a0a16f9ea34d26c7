// A whole pre-norm encoder block per workgroup (one sequence each), for
// small models that are dispatch-bound: LN1 → q·k·v → attention → proj +
// residual → LN2 → fc1 + act → fc2 (+ act2) + residual, in one dispatch.
// Workgroup memory holds the normalised rows (`ns`, later the attention
// output) and the q·k·v rows (`hs`, later the MLP hidden rows); the residual
// stream after attention lives in `y` itself: every element of `y` is
// written and re-read by the same invocation, and rows other invocations
// wrote are read after a storage barrier. No private arrays, so nothing is
// spilled to memory on llvmpipe.

override FC2_ACT: bool = false;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

const SHARED: u32 = 4096u;
var<workgroup> sh: array<f32, SHARED>;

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
    for (var c = 0u; c < d; c++) {
        let v = select(x[off + c], y[off + c], src_is_y);
        sh[r * d + c] = (v - mean) * inv * w[g_at + c] + w[b_at + c];
    }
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
    let n3 = 3u * d;
    let base = g * t * d;
    let hs = t * d;
    let lanes = WG_X;

    for (var r = li; r < t; r += lanes) {
        norm_row(false, base, r, p.o_norm1_g, p.o_norm1_b);
    }
    workgroupBarrier();

    for (var r = 0u; r < t; r++) {
        for (var c = li; c < n3; c += lanes) {
            var s = w[p.o_qkv_b + c];
            let wr = p.o_qkv_w + c * d;
            for (var k = 0u; k < d; k++) {
                s += sh[r * d + k] * w[wr + k];
            }
            sh[hs + r * n3 + c] = s;
        }
    }
    workgroupBarrier();

    // Attention, one (head, query) pair per invocation; the output goes to
    // ns, whose normalised rows the q·k·v step no longer needs.
    let dh = p.head_dim;
    for (var q = li; q < p.heads * t; q += lanes) {
        let h = q / t;
        let i = q % t;
        let qo = hs + i * n3 + h * dh;
        let last = select(t - 1u, i, p.causal == 1u);
        var mx = -3.4e38;
        for (var j = 0u; j <= last; j++) {
            let ko = hs + j * n3 + d + h * dh;
            var s = 0.0;
            for (var c = 0u; c < dh; c++) {
                s += sh[qo + c] * sh[ko + c];
            }
            mx = max(mx, s * p.scale);
        }
        let out = i * d + h * dh;
        for (var c = 0u; c < dh; c++) {
            sh[out + c] = 0.0;
        }
        var l = 0.0;
        for (var j = 0u; j <= last; j++) {
            let ko = hs + j * n3 + d + h * dh;
            let vo = hs + j * n3 + 2u * d + h * dh;
            var s = 0.0;
            for (var c = 0u; c < dh; c++) {
                s += sh[qo + c] * sh[ko + c];
            }
            let e = exp(s * p.scale - mx);
            l += e;
            for (var c = 0u; c < dh; c++) {
                sh[out + c] += e * sh[vo + c];
            }
        }
        let inv = 1.0 / l;
        for (var c = 0u; c < dh; c++) {
            sh[out + c] *= inv;
        }
    }
    workgroupBarrier();

    for (var r = 0u; r < t; r++) {
        for (var c = li; c < d; c += lanes) {
            var s = w[p.o_proj_b + c];
            let wr = p.o_proj_w + c * d;
            for (var k = 0u; k < d; k++) {
                s += sh[r * d + k] * w[wr + k];
            }
            y[base + r * d + c] = x[base + r * d + c] + s;
        }
    }
    storageBarrier();

    for (var r = li; r < t; r += lanes) {
        norm_row(true, base, r, p.o_norm2_g, p.o_norm2_b);
    }
    workgroupBarrier();

    let m = p.mlp;
    for (var r = 0u; r < t; r++) {
        for (var c = li; c < m; c += lanes) {
            var s = w[p.o_fc1_b + c];
            let wr = p.o_fc1_w + c * d;
            for (var k = 0u; k < d; k++) {
                s += sh[r * d + k] * w[wr + k];
            }
            sh[hs + r * m + c] = activate(s);
        }
    }
    workgroupBarrier();

    for (var r = 0u; r < t; r++) {
        for (var c = li; c < d; c += lanes) {
            var s = w[p.o_fc2_b + c];
            let wr = p.o_fc2_w + c * m;
            for (var k = 0u; k < m; k++) {
                s += sh[hs + r * m + k] * w[wr + k];
            }
            if (FC2_ACT) {
                s = activate(s);
            }
            y[base + r * d + c] += s;
        }
    }
}
