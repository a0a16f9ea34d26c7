// Patchify with scalar copies, for tubelet widths that are not a multiple
// of 4 (patchify_vec4.wgsl takes the rest). Indexing: patchify_common.wgsl.

@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WG_X;
    if (r >= p.rows) {
        return;
    }
    let at = run_offsets(r);
    for (var e = 0u; e < 3u * p.kw; e++) {
        y[at.y + e] = x[at.x + e];
    }
}
