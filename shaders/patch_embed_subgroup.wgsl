// The tubelet embedding for 8-lane subgroups: linear_subgroup.wgsl's 2 rows
// × 8 columns per invocation, with each row's values read from the clip in
// place instead of from a patches buffer. A patch row (pixel order, see
// ops::Patchify) is kt·kh runs of 3·kw contiguous values, so the k loop is
// three nested loops over (a, b, run) with no division; only the start of
// each row is found by div/mod, once per invocation. Needs kw % 4 == 0 (runs
// and frame rows start on a vec4) and subgroups of exactly 8.

// (Bindings, load_w and store: linear_common.wgsl, x being the clips; the
// 2×8 step and store: subgroup_2x8.wgsl; tubelet_origin: tubelet.wgsl.)

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(subgroup_invocation_id) lane: u32,
) {
    let m0 = wg.y * 2u * WG_X;
    let n0 = wg.x * 8u;
    let ra = m0 + li;
    let rb = m0 + WG_X + li;
    let xa = tubelet_origin(min(ra, p.m - 1u)) / 4u;
    let xb = tubelet_origin(min(rb, p.m - 1u)) / 4u;
    let run4 = 3u * p.kw / 4u;
    let line4 = 3u * p.width / 4u;
    let frame4 = p.height * line4;
    var wi = min(n0 + lane, p.n - 1u) * (p.k / 4u);
    var acc = Acc2x8();
    for (var a = 0u; a < p.kt; a++) {
        for (var bb = 0u; bb < p.kh; bb++) {
            let at = a * frame4 + bb * line4;
            for (var e = 0u; e < run4; e++) {
                acc = step_2x8(acc, x[xa + at + e], x[xb + at + e], load_w(wi));
                wi++;
            }
        }
    }
    store_2x8(ra, rb, n0, acc);
}
