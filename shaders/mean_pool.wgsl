// Mean over the tokens of [groups, tokens, width], optionally skipping token 0
// (the CLS); one invocation per (group, channel).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.len) {
        return;
    }
    let g = i / p.width;
    let c = i % p.width;
    var sum = 0.0;
    for (var t = p.skip_first; t < p.tokens; t++) {
        sum += x[(g * p.tokens + t) * p.width + c];
    }
    y[i] = sum / f32(p.tokens - p.skip_first);
}
