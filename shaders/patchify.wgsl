// im2col for the tubelet embedding: [B, T, H, W, 3] → [B, nt·nh·nw, 3·kt·kh·kw],
// a linear kernel finishes the Conv3d. One invocation per (token, a, bb) row
// of a tubelet: it reads kw contiguous pixels (3·kw floats) and writes them
// as 3 runs of kw, so the index arithmetic (integer div/mod, scalar on
// llvmpipe) is done once per 3·kw outputs, not per output.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = gid.x + gid.y * nwg.x * WG_X;
    if (r >= p.rows) {
        return;
    }
    let nt = p.frames / p.kt;
    let nh = p.height / p.kh;
    let nw = p.width / p.kw;
    var q = r;
    let bb = q % p.kh;
    q /= p.kh;
    let a = q % p.kt;
    q /= p.kt;
    let tok = q;
    let wp = q % nw;
    q /= nw;
    let hp = q % nh;
    q /= nh;
    let tp = q % nt;
    let b = q / nt;
    let src = (((b * p.frames + tp * p.kt + a) * p.height + hp * p.kh + bb) * p.width + wp * p.kw) * 3u;
    let plane = p.kt * p.kh * p.kw;
    let dst = tok * 3u * plane + (a * p.kh + bb) * p.kw;
    for (var e = 0u; e < p.kw; e = e + 1u) {
        let s = src + 3u * e;
        y[dst + e] = x[s];
        y[dst + plane + e] = x[s + 1u];
        y[dst + 2u * plane + e] = x[s + 2u];
    }
}
