// Patchify with vec4 copies: the tubelet width (and so the frame width) is
// a multiple of 4, so every run starts on a vec4 in x and in y. Indexing:
// patchify_common.wgsl.

@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WG_X;
    if (r >= p.rows) {
        return;
    }
    let at = run_offsets(r) / 4u;
    let n = 3u * p.kw / 4u;
    for (var e = 0u; e < n; e++) {
        y[at.y + e] = x[at.x + e];
    }
}
