// Shared by linear_blocked.wgsl and linear_subgroup.wgsl (after
// linear_common.wgsl): a LayerNorm folded into the linear layer
// (ops::RowNorm). With NORM, an invocation accumulates, beside x·w'ᵀ, the
// sums of its rows' values and squares, all shifted by the row's first
// value (so a large mean costs the variance no precision), and finishes
// each output as (acc − mean·colsum[col]) / sqrt(var + eps): x is read
// once and the LayerNorm is no dispatch of its own. Without NORM the shift
// is the constant 0 and the sums are compiled out.

@group(0) @binding(6) var<storage, read> colsum: array<f32>;
override NORM: bool = false;

// The shift of the row starting at vec4 `at`: its first value (0 without NORM).
fn norm_shift(at: u32) -> vec4<f32> {
    if (NORM) {
        return vec4<f32>(x[at].x);
    }
    return vec4<f32>(0.0);
}

// (mean of the shifted values, 1 / sqrt(var + eps)) from their partial sums.
fn norm_stats(s1: vec4<f32>, s2: vec4<f32>) -> vec2<f32> {
    let n = f32(p.k);
    let mean = dot(s1, vec4<f32>(1.0)) / n;
    let variance = max(dot(s2, vec4<f32>(1.0)) / n - mean * mean, 0.0);
    return vec2<f32>(mean, inverseSqrt(variance + p.eps));
}

// Outputs of columns c..c+4 of a row with statistics `st` (see above).
fn norm_apply4(acc: vec4<f32>, st: vec2<f32>, c: u32) -> vec4<f32> {
    let last = p.n - 1u;
    let cs = vec4<f32>(
        colsum[min(c, last)],
        colsum[min(c + 1u, last)],
        colsum[min(c + 2u, last)],
        colsum[min(c + 3u, last)],
    );
    return (acc - st.x * cs) * st.y;
}
