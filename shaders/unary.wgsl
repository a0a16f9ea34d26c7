// Elementwise functions, one entry point each (the op's UnaryFn picks it):
// y[i] = f(x[i]).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

fn index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG_X;
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn gelu_erf_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < p.len) {
        y[i] = gelu_erf(x[i]);
    }
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn gelu_tanh_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < p.len) {
        y[i] = gelu_tanh(x[i]);
    }
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn sigmoid_main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = index(gid, nwg);
    if (i < p.len) {
        y[i] = sigmoid(x[i]);
    }
}
