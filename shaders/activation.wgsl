// Shared activation functions, prepended to the kernels that use them.

fn erf_approx(v: f32) -> f32 {
    // Abramowitz & Stegun 7.1.26, |error| ≤ 1.5e-7 (WGSL has no erf).
    let a = abs(v);
    let t = 1.0 / (1.0 + 0.3275911 * a);
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    return sign(v) * (1.0 - poly * exp(-a * a));
}

fn gelu_erf(v: f32) -> f32 {
    return 0.5 * v * (1.0 + erf_approx(v * 0.70710678118654752));
}

fn gelu_tanh(v: f32) -> f32 {
    // Clamped so that tanh never sees an argument whose exp overflows.
    let u = clamp(0.7978845608 * (v + 0.044715 * v * v * v), -15.0, 15.0);
    return 0.5 * v * (1.0 + tanh(u));
}

fn sigmoid(v: f32) -> f32 {
    return 1.0 / (1.0 + exp(-v));
}

// The activation a linear kernel fuses, chosen per pipeline by override
// constants that gpu::kernels::linear sets from ops::Activation.
override GELU: bool = false;
override GELU_TANH: bool = false;

fn activate(v: f32) -> f32 {
    if (GELU) {
        if (GELU_TANH) {
            return gelu_tanh(v);
        }
        return gelu_erf(v);
    }
    return v;
}
