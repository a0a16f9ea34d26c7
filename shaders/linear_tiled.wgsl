// Linear layer, workgroup-memory tiled: a 16×16 workgroup computes a 64×64
// block of y = act(x · wᵀ + bias) + residual, staging 64×16 slices of x and w in
// workgroup memory. Discrete GPUs run this fastest; software adapters pay
// too much for its barriers (see gpu::kernels::LinearVariant).

// (Bindings, load_w and store: linear_common.wgsl.)

// 64 rows × 4 vec4 (16 floats of K) each.
// In Arith: f16 halves the workgroup memory and its traffic.
var<workgroup> xs: array<vec4<Arith>, 256>;
var<workgroup> ws: array<vec4<Arith>, 256>;

// K is a multiple of 4 (vec4 rows); the K tail of the last slice reads zeros.
@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let k4 = p.k / 4u;
    let row0 = wid.y * 64u;
    let col0 = wid.x * 64u;
    // Each invocation stages one vec4 of x and one of w per slice.
    let lr = li / 4u;
    let lk = li % 4u;
    let xrow = min(row0 + lr, p.m - 1u);
    let wrow = min(col0 + lr, p.n - 1u);
    var acc: array<array<f32, 4>, 4>;
    for (var k0 = 0u; k0 < k4; k0 += 4u) {
        let kk = k0 + lk;
        var xv = vec4<f32>(0.0);
        var wv = vec4<f32>(0.0);
        if (kk < k4) {
            xv = x[xrow * k4 + kk];
            wv = load_w(wrow * k4 + kk);
        }
        xs[li] = vec4<Arith>(xv);
        ws[li] = vec4<Arith>(wv);
        workgroupBarrier();
        for (var q = 0u; q < 4u; q++) {
            var a: array<vec4<Arith>, 4>;
            var b: array<vec4<Arith>, 4>;
            for (var i = 0u; i < 4u; i++) {
                a[i] = xs[(lid.y + 16u * i) * 4u + q];
                b[i] = ws[(lid.x + 16u * i) * 4u + q];
            }
            for (var i = 0u; i < 4u; i++) {
                let d = dots4(a[i], b[0], b[1], b[2], b[3]);
                for (var j = 0u; j < 4u; j++) {
                    acc[i][j] += d[j];
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            store(row0 + lid.y + 16u * i, col0 + lid.x + 16u * j, acc[i][j]);
        }
    }
}
