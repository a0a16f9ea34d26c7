// One part of a concatenation: dst[g·out_width + dst_offset + j] =
// src[g·src_stride + src_offset + j] for j < len (src_stride 0 broadcasts).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.count) {
        return;
    }
    let g = i / p.len;
    let j = i % p.len;
    dst[g * p.out_width + p.dst_offset + j] = src[g * p.src_stride + p.src_offset + j];
}
