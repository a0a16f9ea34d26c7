// 2-D convolution as an implicit GEMM, register-blocked like
// linear_blocked.wgsl: each invocation computes 4 output pixels × 4 output
// channels, reading each pixel's input channels and each filter row as vec4
// straight from storage (no im2col buffer, no workgroup memory, no
// barriers). cin is a multiple of 4 and groups = 1; conv2d.wgsl serves the
// rest. A window position outside the image reads as zero: its load is
// redirected to element 0 and masked.
// (Bindings and helpers: conv2d_common.wgsl.)

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n0 = gid.x * 4u;
    let m0 = gid.y * 4u;
    if (m0 >= p.m || n0 >= p.cout) {
        return;
    }
    let c4 = p.cin / 4u;
    let row = p.kh * p.kw * c4;
    let o0 = origin(m0);
    let o1 = origin(m0 + 1u);
    let o2 = origin(m0 + 2u);
    let o3 = origin(m0 + 3u);
    // Channels past the edge read the last filter; their results are not stored.
    let w0 = min(n0, p.cout - 1u) * row;
    let w1 = min(n0 + 1u, p.cout - 1u) * row;
    let w2 = min(n0 + 2u, p.cout - 1u) * row;
    let w3 = min(n0 + 3u, p.cout - 1u) * row;
    var c0 = vec4<f32>(0.0);
    var c1 = vec4<f32>(0.0);
    var c2 = vec4<f32>(0.0);
    var c3 = vec4<f32>(0.0);
    for (var ky = 0u; ky < p.kh; ky++) {
        for (var kx = 0u; kx < p.kw; kx++) {
            let t0 = tap(o0, ky, kx);
            let t1 = tap(o1, ky, kx);
            let t2 = tap(o2, ky, kx);
            let t3 = tap(o3, ky, kx);
            let s0 = f32(t0.y);
            let s1 = f32(t1.y);
            let s2 = f32(t2.y);
            let s3 = f32(t3.y);
            let wk = (ky * p.kw + kx) * c4;
            for (var ci = 0u; ci < c4; ci++) {
                let a0 = x[t0.x + ci] * s0;
                let a1 = x[t1.x + ci] * s1;
                let a2 = x[t2.x + ci] * s2;
                let a3 = x[t3.x + ci] * s3;
                let b0 = w[w0 + wk + ci];
                let b1 = w[w1 + wk + ci];
                let b2 = w[w2 + wk + ci];
                let b3 = w[w3 + wk + ci];
                c0 += vec4<f32>(dot(a0, b0), dot(a0, b1), dot(a0, b2), dot(a0, b3));
                c1 += vec4<f32>(dot(a1, b0), dot(a1, b1), dot(a1, b2), dot(a1, b3));
                c2 += vec4<f32>(dot(a2, b0), dot(a2, b1), dot(a2, b2), dot(a2, b3));
                c3 += vec4<f32>(dot(a3, b0), dot(a3, b1), dot(a3, b2), dot(a3, b3));
            }
        }
    }
    store(m0, n0, c0.x);
    store(m0, n0 + 1u, c0.y);
    store(m0, n0 + 2u, c0.z);
    store(m0, n0 + 3u, c0.w);
    store(m0 + 1u, n0, c1.x);
    store(m0 + 1u, n0 + 1u, c1.y);
    store(m0 + 1u, n0 + 2u, c1.z);
    store(m0 + 1u, n0 + 3u, c1.w);
    store(m0 + 2u, n0, c2.x);
    store(m0 + 2u, n0 + 1u, c2.y);
    store(m0 + 2u, n0 + 2u, c2.z);
    store(m0 + 2u, n0 + 3u, c2.w);
    store(m0 + 3u, n0, c3.x);
    store(m0 + 3u, n0 + 1u, c3.y);
    store(m0 + 3u, n0 + 2u, c3.z);
    store(m0 + 3u, n0 + 3u, c3.w);
}
