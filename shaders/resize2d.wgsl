// Channels-last images resized with half-pixel centres (TF's
// half_pixel_centers, OpenCV's INTER_LINEAR for bilinear), edges clamped;
// one invocation per output value. `nearest` and `bilinear` entry points.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

struct Out {
    b: u32,
    oy: u32,
    ox: u32,
    ch: u32,
}

fn decompose(i: u32) -> Out {
    let ch = i % p.channels;
    var q = i / p.channels;
    let ox = q % p.out_w;
    q /= p.out_w;
    return Out(q / p.out_h, q % p.out_h, ox, ch);
}

fn at(o: Out, iy: u32, ix: u32) -> f32 {
    return x[((o.b * p.height + iy) * p.width + ix) * p.channels + o.ch];
}

fn index(i: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return i.x + i.y * nwg.x * WG_X;
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn nearest(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i >= p.len) {
        return;
    }
    let o = decompose(i);
    let sy = min(u32(floor((f32(o.oy) + 0.5) * f32(p.height) / f32(p.out_h))), p.height - 1u);
    let sx = min(u32(floor((f32(o.ox) + 0.5) * f32(p.width) / f32(p.out_w))), p.width - 1u);
    y[i] = at(o, sy, sx);
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn bilinear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i >= p.len) {
        return;
    }
    let o = decompose(i);
    let fy = (f32(o.oy) + 0.5) * f32(p.height) / f32(p.out_h) - 0.5;
    let fx = (f32(o.ox) + 0.5) * f32(p.width) / f32(p.out_w) - 0.5;
    let y0f = floor(fy);
    let x0f = floor(fx);
    let y0 = min(u32(max(y0f, 0.0)), p.height - 1u);
    let y1 = min(u32(max(y0f + 1.0, 0.0)), p.height - 1u);
    let x0 = min(u32(max(x0f, 0.0)), p.width - 1u);
    let x1 = min(u32(max(x0f + 1.0, 0.0)), p.width - 1u);
    let wy = fy - y0f;
    let wx = fx - x0f;
    let top = at(o, y0, x0) * (1.0 - wx) + at(o, y0, x1) * wx;
    let bottom = at(o, y1, x0) * (1.0 - wx) + at(o, y1, x1) * wx;
    y[i] = top * (1.0 - wy) + bottom * wy;
}
