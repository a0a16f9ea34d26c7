// im2col for the tubelet embedding: [B, T, H, W, 3] → [B, nt·nh·nw, 3·kt·kh·kw],
// one invocation per output element; a linear kernel finishes the Conv3d.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.len) {
        return;
    }
    let cols = 3u * p.kt * p.kh * p.kw;
    let nt = p.frames / p.kt;
    let nh = p.height / p.kh;
    let nw = p.width / p.kw;
    var col = i % cols;
    var tok = i / cols;
    let e = col % p.kw;
    col /= p.kw;
    let bb = col % p.kh;
    col /= p.kh;
    let a = col % p.kt;
    let c = col / p.kt;
    let wp = tok % nw;
    tok /= nw;
    let hp = tok % nh;
    tok /= nh;
    let tp = tok % nt;
    let b = tok / nt;
    let ft = tp * p.kt + a;
    let fh = hp * p.kh + bb;
    let fw = wp * p.kw + e;
    y[i] = x[(((b * p.frames + ft) * p.height + fh) * p.width + fw) * 3u + c];
}
