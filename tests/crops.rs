//! The visual inputs cut on the GPU and the CPU against OpenCV's own
//! resize on real vtest frames (tools/make_vtest_excerpt.py wrote the
//! reference crops with cv2.resize INTER_LINEAR): all three inputs at 112 and
//! 224, for a detected pedestrian and for boxes touching the frame's edges.
//! Tolerance: 1/255 against OpenCV (it rounds to u8 in fixed point), 1e-5
//! between the backends.

mod common;

use std::path::Path;
use std::sync::Arc;

use common::run_both;
use vitped::config::VisualInput;
use vitped::graph::Graph;
use vitped::ops::{CropResize, CROP_ROW};
use vitped::perception::crops::crop_row;

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/vtest-excerpt/crops"
);

fn rgb(path: &Path) -> (usize, usize, Vec<f32>) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .into_iter()
        .map(|v| v as f32 / 255.0)
        .collect();
    (w as usize, h as usize, data)
}

#[test]
fn gpu_and_cpu_crops_match_opencv_on_real_frames() {
    let cases: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(Path::new(DIR).join("cases.json")).unwrap())
            .unwrap();
    let cases = cases["cases"].as_array().unwrap();
    assert!(cases.len() >= 24, "{} cases", cases.len());
    let mut worst = (0f32, 0f32);
    for c in cases {
        let (w, h, frame) = rgb(&Path::new(DIR).join(c["frame"].as_str().unwrap()));
        let size = c["size"].as_u64().unwrap() as usize;
        let b: Vec<f64> = c["box"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let input = match c["input"].as_str().unwrap() {
            "local_context" => VisualInput::LocalContext,
            "local_surround" => VisualInput::LocalSurround,
            _ => VisualInput::GlobalContext,
        };
        let row = crop_row(input, [b[0], b[1], b[2], b[3]], 0, w, h, size);
        let mut g = Graph::default();
        let frames = g.input("frames", vec![1, h, w, 3]);
        let table = g.constant("table", vec![1, CROP_ROW], Arc::new(row.encode().to_vec()));
        let y = g.temp("crop", vec![1, size, size, 3]);
        g.push(CropResize {
            frames,
            table,
            y,
            frame_count: 1,
            height: h,
            width: w,
            crops: 1,
            size,
        })
        .unwrap();
        let (reference, gpu) = run_both(&g, &[frame], y, None);
        let (_, _, want) = rgb(&Path::new(DIR).join(c["file"].as_str().unwrap()));
        let what = c["file"].as_str().unwrap();
        let e_cv = reference
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        let e_gpu = reference
            .iter()
            .zip(&gpu)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(
            e_cv <= 1.0 / 255.0 + 1e-6,
            "{what}: CPU vs OpenCV {:.2}/255 ({row:?})",
            e_cv * 255.0
        );
        assert!(e_gpu <= 1e-5, "{what}: GPU vs CPU {e_gpu:e}");
        worst = (worst.0.max(e_cv), worst.1.max(e_gpu));
    }
    eprintln!(
        "worst: {:.3}/255 against OpenCV, {:.1e} GPU vs CPU",
        worst.0 * 255.0,
        worst.1
    );
}

#[test]
fn crop_geometry_follows_the_benchmark() {
    use vitped::perception::crops::{crop_box, pad_resize};
    // 20×40 box: c = 30, each side moves 15; squarify widens to 70×70.
    assert_eq!(
        crop_box([100.0, 100.0, 120.0, 140.0], 768, 576),
        [75, 85, 145, 155]
    );
    // Touching the left edge: clipped to 0, then squarified and shifted back in.
    let b = crop_box([0.0, 3.5, 41.25, 120.0], 768, 576);
    assert_eq!(b[0], 0);
    // At the right edge the box shifts left so that x2 = W.
    let b = crop_box([730.5, 425.0, 767.0, 575.0], 768, 576);
    assert_eq!(b[2], 768);
    // A 70×35 crop into 112: k = 1.6 → 112×56 at (0, 28).
    assert_eq!(pad_resize(70, 35, 112), [0, 28, 112, 56]);
}
