// Shared by patchify.wgsl and patchify_vec4.wgsl (prepended to each): im2col
// for the tubelet embedding, [B, T, H, W, 3] → [B, nt·nh·nw, kt·kh·kw·3],
// each row a tubelet's pixels in memory order, so a row is kt·kh runs of
// 3·kw contiguous values. One invocation copies one run: the index
// arithmetic (integer div/mod, scalar on llvmpipe) is done once per run.

@group(0) @binding(0) var<uniform> p: Params;

// Where run `r` starts in x and in y, in floats (tubelet_origin:
// tubelet.wgsl).
fn run_offsets(r: u32) -> vec2<u32> {
    let bb = r % p.kh;
    let a = (r / p.kh) % p.kt;
    let tok = r / (p.kh * p.kt);
    let src = tubelet_origin(tok) + (a * p.height + bb) * p.width * 3u;
    return vec2<u32>(src, r * 3u * p.kw);
}
