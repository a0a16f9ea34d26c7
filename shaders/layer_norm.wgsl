// LayerNorm over the last axis (biased variance), two ways:
// - per_row: one invocation per row, no barriers, two passes over the row
//   (mean, then variance). Software adapters, where barriers are costly.
// - per_workgroup: one 64-wide workgroup per row, strided coalesced loads and
//   tree reductions in workgroup memory. Hardware GPUs.

// Without AFFINE, gamma and beta are not applied (the standardisation of a
// LayerNorm folded into the next linear layer, ops::RowNorm).
override AFFINE: bool = true;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
@group(0) @binding(3) var<storage, read> beta: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

fn affine(v: f32, c: u32) -> f32 {
    if (AFFINE) {
        return v * gamma[c] + beta[c];
    }
    return v;
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn per_row(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let row = gid.x + gid.y * nwg.x * WG_X;
    if (row >= p.rows) {
        return;
    }
    let off = row * p.width;
    let n = f32(p.width);
    var sum = 0.0;
    for (var c = 0u; c < p.width; c++) {
        sum += x[off + c];
    }
    let mean = sum / n;
    var sq = 0.0;
    for (var c = 0u; c < p.width; c++) {
        let v = x[off + c] - mean;
        sq += v * v;
    }
    let inv = 1.0 / sqrt(sq / n + p.eps);
    for (var c = 0u; c < p.width; c++) {
        y[off + c] = affine((x[off + c] - mean) * inv, c);
    }
}

var<workgroup> part: array<f32, WG_X>;

// The sum of `v` over the workgroup, returned to every invocation.
fn total(v: f32, li: u32) -> f32 {
    part[li] = v;
    workgroupBarrier();
    for (var s = WG_X / 2u; s > 0u; s = s / 2u) {
        if (li < s) {
            part[li] += part[li + s];
        }
        workgroupBarrier();
    }
    let r = part[0];
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn per_workgroup(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let row = wid.x + wid.y * nwg.x;
    if (row >= p.rows) {
        return;
    }
    let off = row * p.width;
    let n = f32(p.width);
    var s = 0.0;
    for (var c = li; c < p.width; c += WG_X) {
        s += x[off + c];
    }
    let mean = total(s, li) / n;
    var q = 0.0;
    for (var c = li; c < p.width; c += WG_X) {
        let v = x[off + c] - mean;
        q += v * v;
    }
    let inv = 1.0 / sqrt(total(q, li) / n + p.eps);
    for (var c = li; c < p.width; c += WG_X) {
        y[off + c] = affine((x[off + c] - mean) * inv, c);
    }
}
