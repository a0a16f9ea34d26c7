// Crops cut from frames and resized bilinearly (half-pixel centres, OpenCV's
// INTER_LINEAR edge rule) into their target rectangle of a size×size output;
// one invocation per output pixel (x) and crop (y), all crops in one dispatch.
// Table rows: frame, src x y w h, dst x y w h, grey x0 y0 x1 y1, 3 unused.

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> frames: array<f32>;
@group(0) @binding(2) var<storage, read> table: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

const ROW: u32 = 16u;

struct Tap {
    s: u32,
    a: f32,
}

fn tap(d: u32, src: u32, dst: u32) -> Tap {
    let f = (f32(d) + 0.5) * (f32(src) / f32(dst)) - 0.5;
    var s = i32(floor(f));
    var a = f - floor(f);
    if (s < 0) {
        s = 0;
        a = 0.0;
    }
    if (s >= i32(src) - 1) {
        s = i32(src) - 1;
        a = 0.0;
    }
    return Tap(u32(s), a);
}

fn pixel(base: u32, x: u32, yy: u32, grey: vec4<u32>) -> vec3<f32> {
    if (x >= grey.x && x < grey.z && yy >= grey.y && yy < grey.w) {
        return vec3<f32>(128.0 / 255.0);
    }
    let i = base + (yy * p.width + x) * 3u;
    return vec3<f32>(frames[i], frames[i + 1u], frames[i + 2u]);
}

@compute @workgroup_size(WG_X, WG_Y, WG_Z)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let pix = gid.x;
    let c = gid.y;
    if (pix >= p.size * p.size || c >= p.crops) {
        return;
    }
    let r = c * ROW;
    let base = u32(table[r]) * p.height * p.width * 3u;
    let src = vec4<u32>(u32(table[r + 1u]), u32(table[r + 2u]), u32(table[r + 3u]), u32(table[r + 4u]));
    let dst = vec4<u32>(u32(table[r + 5u]), u32(table[r + 6u]), u32(table[r + 7u]), u32(table[r + 8u]));
    let grey = vec4<u32>(u32(table[r + 9u]), u32(table[r + 10u]), u32(table[r + 11u]), u32(table[r + 12u]));
    let oy = pix / p.size;
    let ox = pix - oy * p.size;
    let o = (c * p.size * p.size + pix) * 3u;
    var v = vec3<f32>(0.0);
    if (ox >= dst.x && oy >= dst.y && ox < dst.x + dst.z && oy < dst.y + dst.w) {
        let tx = tap(ox - dst.x, src.z, dst.z);
        let ty = tap(oy - dst.y, src.w, dst.w);
        let x0 = src.x + tx.s;
        let x1 = src.x + min(tx.s + 1u, src.z - 1u);
        let y0 = src.y + ty.s;
        let y1 = src.y + min(ty.s + 1u, src.w - 1u);
        let top = pixel(base, x0, y0, grey) * (1.0 - tx.a) + pixel(base, x1, y0, grey) * tx.a;
        let bottom = pixel(base, x0, y1, grey) * (1.0 - tx.a) + pixel(base, x1, y1, grey) * tx.a;
        v = top * (1.0 - ty.a) + bottom * ty.a;
    }
    y[o] = v.x;
    y[o + 1u] = v.y;
    y[o + 2u] = v.z;
}
