// FT-Transformer feature tokenizer: y[r, f, :] = x[r, f] · w[f, :] + b[f, :].

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.len) {
        return;
    }
    let c = i % p.width;
    let token = i / p.width;
    let f = token % p.features;
    y[i] = x[token] * w[f * p.width + c] + b[f * p.width + c];
}
