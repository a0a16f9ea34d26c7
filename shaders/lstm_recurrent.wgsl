// The recurrence of a single-layer LSTM (gates i, f, g, o; zero initial state)
// over xproj = x·W_ihᵀ + bias: one workgroup per sequence, the hidden
// state in workgroup memory (ping-pong, so a step reads only the previous
// state). The four gates of a unit share one pass over h.

const MAX_HIDDEN: u32 = 1024u;

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> xproj: array<f32>;
@group(0) @binding(2) var<storage, read> w_hh: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

var<workgroup> h_state: array<f32, 2048>; // two halves of MAX_HIDDEN
var<workgroup> c_state: array<f32, MAX_HIDDEN>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wid.x;
    let hs = p.hidden;
    for (var j = lid.x; j < hs; j += WG_X) {
        h_state[j] = 0.0;
        c_state[j] = 0.0;
    }
    workgroupBarrier();
    for (var t = 0u; t < p.steps; t++) {
        let hin = (t % 2u) * MAX_HIDDEN;
        let hout = MAX_HIDDEN - hin;
        let xp = (b * p.steps + t) * 4u * hs;
        for (var j = lid.x; j < hs; j += WG_X) {
            var z = vec4<f32>(xproj[xp + j], xproj[xp + hs + j], xproj[xp + 2u * hs + j], xproj[xp + 3u * hs + j]);
            for (var k = 0u; k < hs; k++) {
                let hk = h_state[hin + k];
                z += hk * vec4<f32>(
                    w_hh[j * hs + k],
                    w_hh[(hs + j) * hs + k],
                    w_hh[(2u * hs + j) * hs + k],
                    w_hh[(3u * hs + j) * hs + k],
                );
            }
            let c = sigmoid(z.y) * c_state[j] + sigmoid(z.x) * tanh(clamp(z.z, -15.0, 15.0));
            c_state[j] = c;
            h_state[hout + j] = sigmoid(z.w) * tanh(clamp(c, -15.0, 15.0));
        }
        workgroupBarrier();
    }
    let last = (p.steps % 2u) * MAX_HIDDEN;
    for (var j = lid.x; j < hs; j += WG_X) {
        y[b * hs + j] = h_state[last + j];
    }
}
