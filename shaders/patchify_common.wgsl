// Shared by patchify.wgsl and patchify_vec4.wgsl (prepended to each): im2col
// for the tubelet embedding, [B, T, H, W, 3] → [B, nt·nh·nw, kt·kh·kw·3],
// each row a tubelet's pixels in memory order, so a row is kt·kh runs of
// 3·kw contiguous values. One invocation copies one run: the index
// arithmetic (integer div/mod, scalar on llvmpipe) is done once per run.

@group(0) @binding(0) var<uniform> p: Params;

// Where run `r` starts in x and in y, in floats.
fn run_offsets(r: u32) -> vec2<u32> {
    let nt = p.frames / p.kt;
    let nh = p.height / p.kh;
    let nw = p.width / p.kw;
    var q = r;
    let bb = q % p.kh;
    q /= p.kh;
    let a = q % p.kt;
    q /= p.kt;
    let wp = q % nw;
    q /= nw;
    let hp = q % nh;
    q /= nh;
    let tp = q % nt;
    let b = q / nt;
    let src = (((b * p.frames + tp * p.kt + a) * p.height + hp * p.kh + bb) * p.width + wp * p.kw) * 3u;
    return vec2<u32>(src, r * 3u * p.kw);
}
