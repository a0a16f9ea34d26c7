// Shared by the vec4 linear kernels (linear_blocked, linear_tiled,
// linear_subgroup; prepended to each): the bindings, the weight load that
// widens f16 weights, and the guarded store of one output with its bias,
// activation and residual.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<storage, read> residual: array<f32>;

// Weights are f32, or f16 pairs packed in u32s when the plan stores them so
// (W_F16, gpu::plan): `i` counts vec4s of f32 either way.
override W_F16: bool = false;

fn load_w(i: u32) -> vec4<f32> {
    if (W_F16) {
        let v = w[i / 2u];
        let h = select(v.xy, v.zw, (i & 1u) == 1u);
        return vec4<f32>(unpack2x16float(h.x), unpack2x16float(h.y));
    }
    return bitcast<vec4<f32>>(w[i]);
}

fn store(row: u32, col: u32, v: f32) {
    if (row < p.m && col < p.n) {
        var b = 0.0;
        if (p.has_bias == 1u) {
            b = bias[col];
        }
        var r = 0.0;
        if (p.has_residual == 1u) {
            r = residual[row * p.n + col];
        }
        y[row * p.n + col] = activate(v + b) + r;
    }
}

