// The activation every convolution kernel fuses, chosen per pipeline
// (CONV_ACT: 0 none, 1 ReLU, 2 LeakyReLU with p.slope, 3 SiLU, 4 ReLU6); prepended to
// conv2d.wgsl and the conv2d_common.wgsl kernels.

override CONV_ACT: u32 = 0u;

fn conv_act(v: f32) -> f32 {
    switch (CONV_ACT) {
        case 1u: { return max(v, 0.0); }
        case 2u: { return select(p.slope * v, v, v >= 0.0); }
        case 3u: { return v / (1.0 + exp(-v)); }
        case 4u: { return clamp(v, 0.0, 6.0); }
        default: { return v; }
    }
}

