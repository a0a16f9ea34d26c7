// Elementwise ops: GELU (erf or tanh), sigmoid and the residual add.
// Unary modes ignore `b`.

struct Params {
    len: u32,
    mode: u32, // 0 gelu erf, 1 gelu tanh, 2 sigmoid, 3 add
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i >= p.len) {
        return;
    }
    let v = a[i];
    switch p.mode {
        case 0u: { y[i] = gelu_erf(v); }
        case 1u: { y[i] = gelu_tanh(v); }
        case 2u: { y[i] = sigmoid(v); }
        default: { y[i] = v + b[i]; }
    }
}
