// Shared by linear_subgroup.wgsl and conv2d_subgroup.wgsl (prepended to
// each): two output rows × 8 output columns per invocation, the 8 columns'
// weight vec4 loaded one per lane and handed to every lane of the 8-lane
// subgroup by subgroupBroadcast. Called in uniform control flow only.

struct Acc2x8 {
    a0: vec4<f32>,
    a1: vec4<f32>,
    b0: vec4<f32>,
    b1: vec4<f32>,
}

// One step: rows `u` and `v` against the subgroup's 8 weight vec4 (`own` is
// this lane's, column n0 + lane).
fn step_2x8(acc: Acc2x8, u: vec4<f32>, v: vec4<f32>, own: vec4<f32>) -> Acc2x8 {
    let w0 = subgroupBroadcast(own, 0u);
    let w1 = subgroupBroadcast(own, 1u);
    let w2 = subgroupBroadcast(own, 2u);
    let w3 = subgroupBroadcast(own, 3u);
    let w4 = subgroupBroadcast(own, 4u);
    let w5 = subgroupBroadcast(own, 5u);
    let w6 = subgroupBroadcast(own, 6u);
    let w7 = subgroupBroadcast(own, 7u);
    return Acc2x8(
        acc.a0 + vec4<f32>(dot(u, w0), dot(u, w1), dot(u, w2), dot(u, w3)),
        acc.a1 + vec4<f32>(dot(u, w4), dot(u, w5), dot(u, w6), dot(u, w7)),
        acc.b0 + vec4<f32>(dot(v, w0), dot(v, w1), dot(v, w2), dot(v, w3)),
        acc.b1 + vec4<f32>(dot(v, w4), dot(v, w5), dot(v, w6), dot(v, w7)),
    );
}

// Columns n0..n0+8 of rows `ra` and `rb`, through the kernel's own `store`.
fn store_2x8(ra: u32, rb: u32, n0: u32, acc: Acc2x8) {
    for (var j = 0u; j < 4u; j++) {
        store(ra, n0 + j, acc.a0[j]);
        store(ra, n0 + 4u + j, acc.a1[j]);
        store(rb, n0 + j, acc.b0[j]);
        store(rb, n0 + 4u + j, acc.b1[j]);
    }
}
