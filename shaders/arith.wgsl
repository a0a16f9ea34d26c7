// Prepended to every kernel, after `alias Arith = f32;` or, where a plan asks
// for f16 arithmetic, `enable f16; alias Arith = f16;` (gpu::kernel): the type
// the linear kernels multiply in.

// The dot products of `a` with `b0..b3`, each summed in Arith, widened to f32
// for the caller to accumulate: f16 rounding stays within one vec4 of K.
fn dots4(a: vec4<Arith>, b0: vec4<Arith>, b1: vec4<Arith>, b2: vec4<Arith>, b3: vec4<Arith>) -> vec4<f32> {
    return vec4<f32>(vec4<Arith>(dot(a, b0), dot(a, b1), dot(a, b2), dot(a, b3)));
}
