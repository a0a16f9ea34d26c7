// 2-D convolution over channels-last images, direct: one invocation per
// output value (b, oy, ox, co), summing kh·kw·cin/groups products; padding
// reads as zero. The fused activation is chosen per pipeline (CONV_ACT:
// 0 none, 1 ReLU, 2 LeakyReLU with p.slope, 3 SiLU).

// (conv_act: conv_act.wgsl.)

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.len) {
        return;
    }
    let co = i % p.cout;
    var q = i / p.cout;
    let ox = q % p.ow;
    q /= p.ow;
    let oy = q % p.oh;
    let b = q / p.oh;
    let gin = p.cin / p.groups;
    let g = co / (p.cout / p.groups);
    var s = 0.0;
    if (p.has_bias == 1u) {
        s = bias[co];
    }
    for (var ky = 0u; ky < p.kh; ky++) {
        // Unsigned wrap-around makes a row above the image a huge index.
        let iy = oy * p.sh + ky - p.pad_top;
        if (oy * p.sh + ky < p.pad_top || iy >= p.height) {
            continue;
        }
        for (var kx = 0u; kx < p.kw; kx++) {
            let ix = ox * p.sw + kx - p.pad_left;
            if (ox * p.sw + kx < p.pad_left || ix >= p.width) {
                continue;
            }
            let px = ((b * p.height + iy) * p.width + ix) * p.cin + g * gin;
            let wk = ((co * p.kh + ky) * p.kw + kx) * gin;
            for (var ci = 0u; ci < gin; ci++) {
                s += x[px + ci] * w[wk + ci];
            }
        }
    }
    y[i] = conv_act(s);
}
