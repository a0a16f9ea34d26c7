// Adds positional encodings to [groups, tokens, width]: a learned table, or
// the sinusoidal PE computed here (same f32 formula as cpu::embed::sinusoidal).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> table: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG_X;
    if (i >= p.len) {
        return;
    }
    let pos = (i / p.width) % p.tokens;
    let c = i % p.width;
    var pe = 0.0;
    if (p.has_table == 1u) {
        pe = table[pos * p.width + c];
    } else {
        let i2 = f32(c - c % 2u);
        let angle = f32(pos) * exp(-(i2 / f32(p.width)) * log(10000.0));
        if (c % 2u == 0u) {
            pe = sin(angle);
        } else {
            pe = cos(angle);
        }
    }
    y[i] = x[i] + pe;
}
