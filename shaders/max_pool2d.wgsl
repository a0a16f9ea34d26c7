// Max over kernel windows of channels-last images, one invocation per output
// value; padding never wins.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.len) {
        return;
    }
    let ch = i % p.channels;
    var q = i / p.channels;
    let ox = q % p.ow;
    q /= p.ow;
    let oy = q % p.oh;
    let b = q / p.oh;
    var m = -3.4028235e38;
    for (var ky = 0u; ky < p.kh; ky++) {
        let sy = oy * p.sh + ky;
        if (sy < p.pad_top || sy - p.pad_top >= p.height) {
            continue;
        }
        for (var kx = 0u; kx < p.kw; kx++) {
            let sx = ox * p.sw + kx;
            if (sx < p.pad_left || sx - p.pad_left >= p.width) {
                continue;
            }
            m = max(m, x[((b * p.height + sy - p.pad_top) * p.width + sx - p.pad_left) * p.channels + ch]);
        }
    }
    y[i] = m;
}
