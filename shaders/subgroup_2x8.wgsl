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
    // Broadcast in f32, multiply in Arith (gpu::kernel).
    let w0 = vec4<Arith>(subgroupBroadcast(own, 0u));
    let w1 = vec4<Arith>(subgroupBroadcast(own, 1u));
    let w2 = vec4<Arith>(subgroupBroadcast(own, 2u));
    let w3 = vec4<Arith>(subgroupBroadcast(own, 3u));
    let w4 = vec4<Arith>(subgroupBroadcast(own, 4u));
    let w5 = vec4<Arith>(subgroupBroadcast(own, 5u));
    let w6 = vec4<Arith>(subgroupBroadcast(own, 6u));
    let w7 = vec4<Arith>(subgroupBroadcast(own, 7u));
    let a = vec4<Arith>(u);
    let b = vec4<Arith>(v);
    return Acc2x8(
        acc.a0 + dots4(a, w0, w1, w2, w3),
        acc.a1 + dots4(a, w4, w5, w6, w7),
        acc.b0 + dots4(b, w0, w1, w2, w3),
        acc.b1 + dots4(b, w4, w5, w6, w7),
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
