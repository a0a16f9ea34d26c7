// Shared by the patchify kernels and patch_embed_subgroup.wgsl (prepended
// to each; their Params carry frames, height, width, kt, kh, kw): where a
// tubelet starts in the clips [B, T, H, W, 3].

// The first value of token `tok`'s tubelet in the clips, in floats (tokens
// ordered t', h', w', t' slowest, clips one after the other). Integer
// div/mod, scalar on llvmpipe: callers do it once per run or per row.
fn tubelet_origin(tok: u32) -> u32 {
    let nt = p.frames / p.kt;
    let nh = p.height / p.kh;
    let nw = p.width / p.kw;
    var q = tok;
    let wp = q % nw;
    q /= nw;
    let hp = q % nh;
    q /= nh;
    let tp = q % nt;
    let b = q / nt;
    return (((b * p.frames + tp * p.kt) * p.height + hp * p.kh) * p.width + wp * p.kw) * 3u;
}
