//! The pixels path: track readers on real files, `vitped predict` on the
//! vtest excerpt, the streaming predictor against a from-scratch recompute
//! of every window, and named errors for bad frame and track files.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use common::{gpu, tmp, vitped};
use vitped::config::VisualInput;
use vitped::graph::Graph;
use vitped::io::tensor::Tensor;
use vitped::media::frames::FrameSource;
use vitped::ops::{CropResize, CROP_ROW};
use vitped::perception::crops::crop_row;
use vitped::perception::tracks::Tracks;
use vitped::runtime::stream::{StreamOptions, StreamingPredictor};
use vitped::{Backend, Model, Session};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn fixture(p: &str) -> PathBuf {
    Path::new(ROOT).join("tests/fixtures").join(p)
}

#[test]
fn mot_files_are_read() {
    let t = Tracks::read(&fixture("mot/TUD-Campus/gt.txt")).unwrap();
    let rows: usize = t.frames.values().map(Vec::len).sum();
    assert_eq!(rows, 359);
    assert_eq!(t.frames.keys().next(), Some(&1));
    let first = &t.at(1)[0];
    assert_eq!(first.track, "1");
    assert_eq!(first.bbox, [399.0, 182.0, 520.0, 411.0]);
    let s = Tracks::read(&fixture("mot/TUD-Stadtmitte/test.txt")).unwrap();
    assert!(s.frames.len() > 100);
}

#[test]
fn bad_track_and_frame_files_are_named() {
    let cases = [
        (
            "bad-field.txt",
            "1,1,10,20,abc,40,1,-1,-1,-1\n",
            "line 1, field `width`: `abc` is not a number",
        ),
        (
            "bad-frame.txt",
            "1,1,10,20,30,40\n0,2,10,20,30,40\n",
            "line 2, field `frame`",
        ),
        (
            "empty-box.txt",
            "3,1,10,20,0,40\n",
            "sides must be positive",
        ),
        ("short.txt", "3,1,10\n", "has 3 fields"),
        (
            "twice.txt",
            "3,1,10,20,30,40\n3,1,11,20,30,40\n",
            "frame 3 has track `1` twice",
        ),
        (
            "inverted.csv",
            "frame,track,x1,y1,x2,y2\n1,a,50,20,10,40\n",
            "empty or inverted",
        ),
        (
            "nan.csv",
            "frame,track,x1,y1,x2,y2\n1,a,NaN,20,30,40\n",
            "not finite",
        ),
    ];
    for (name, text, needle) in cases {
        let p = tmp(name);
        std::fs::write(&p, text).unwrap();
        let e = Tracks::read(&p).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(needle), "{name}: {e}");
    }
    let empty = tmp("no-frames");
    std::fs::create_dir_all(&empty).unwrap();
    let e = FrameSource::folder(&empty).err().unwrap().to_string();
    assert!(e.contains("holds no .jpg"), "{e}");
    let bad = tmp("bad-frames");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("000001.jpg"), b"not a jpeg").unwrap();
    let e = FrameSource::folder(&bad)
        .unwrap()
        .next_frame()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("000001.jpg") && e.contains("not a readable image"),
        "{e}"
    );
}

#[test]
fn video_without_ffmpeg_says_how_to_install_it() {
    let video = tmp("clip.avi");
    std::fs::write(&video, b"RIFF").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args(["predict", "--video", video.to_str().unwrap()])
        .args([
            "--tracks",
            fixture("vtest-excerpt/tracks.txt").to_str().unwrap(),
        ])
        .args([
            "--weights",
            &format!("{ROOT}/weights/bbox-only-jaad_all.safetensors"),
        ])
        .args([
            "--out",
            tmp("no-ffmpeg").to_str().unwrap(),
            "--backend",
            "cpu",
        ])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("apt-get install ffmpeg") && err.contains("--frames"),
        "{err}"
    );
}

#[test]
fn predict_writes_the_csv_and_an_overlay_per_frame() {
    let out = tmp("vtest");
    let saved = tmp("inputs.safetensors");
    let (ok, stdout, err) = vitped(&[
        "predict",
        "--frames",
        fixture("vtest-excerpt/img1").to_str().unwrap(),
        "--tracks",
        fixture("vtest-excerpt/tracks.txt").to_str().unwrap(),
        "--weights",
        &format!("{ROOT}/weights/bbox-only-jaad_all.safetensors"),
        "--out",
        out.to_str().unwrap(),
        "--save-inputs",
        saved.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        stdout.contains("predictions:") && stdout.contains("overlay frames"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("frame,track,probability"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert!(rows.len() > 40, "{} rows", rows.len());
    // A window spans 15/30 s of the track: at the excerpt's 10 fps
    // (seqinfo.ini), 6 frames, so nothing before frame 6.
    assert!(rows.iter().all(|r| r[0].parse::<usize>().unwrap() >= 6));
    assert!(rows.iter().any(|r| r[0] == "6"));
    let overlays = std::fs::read_dir(out.join("overlay")).unwrap().count();
    assert_eq!(overlays, 40);
    let img = image::open(out.join("overlay/000030.png"))
        .unwrap()
        .to_rgb8();
    assert_eq!(img.dimensions(), (768, 576));
    let coloured = img
        .pixels()
        .filter(|p| (p[0] > 200 && p[1] < 60) || (p[1] > 180 && p[0] < 60 && p[2] < 90))
        .count();
    assert!(
        coloured > 300,
        "boxes drawn red or green: {coloured} pixels"
    );
    // The frame number on a dark plate at the top left, the legend's red
    // swatch at the bottom left.
    let dark = |p: &image::Rgb<u8>| p.0 == [20, 20, 20];
    assert!(dark(img.get_pixel(1, 1)), "{:?}", img.get_pixel(1, 1));
    let swatch = (0..40)
        .flat_map(|x| (500..576).map(move |y| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0 == [230, 30, 30])
        .count();
    assert!(swatch > 20, "legend swatch: {swatch} pixels");
    // The saved inputs run again give the same probabilities.
    let f = vitped::io::read(&saved).unwrap();
    assert_eq!(f.tensors["frame"].shape, [rows.len()]);
    let model =
        Model::load(&Path::new(ROOT).join("weights/bbox-only-jaad_all.safetensors")).unwrap();
    let p = Session::new(&model, &Backend::cpu(), 64, &[])
        .unwrap()
        .predict(&f.tensors)
        .unwrap();
    for (r, q) in rows.iter().zip(&p.probability) {
        assert!(
            (r[2].parse::<f32>().unwrap() - q).abs() < 1e-4,
            "{r:?} vs {q}"
        );
    }
}

/// A small random model with all three visual inputs and a box stream.
fn visual_model() -> Model {
    let v = |name: &str, input: &str| {
        format!(
            r#"{{ "kind": "vivit", "name": "{name}", "input": "{input}", "image_size": [32, 32], "tubelet": [2, 8, 8],
                 "arch": "factorised", "d_model": 16, "heads": 2, "mlp_dim": 16, "layers": 1, "temporal_layers": 1 }}"#
        )
    };
    let cfg = format!(
        r#"{{ "format": "vitped-1", "frames": 6, "streams": [
            {{ "kind": "nonvisual", "name": "bbox", "features": ["bbox", "speed"], "d_model": 8, "heads": 2, "layers": 1, "mlp_dim": 8 }},
            {}, {}, {} ], "fusion": {{ "kind": "concat_ffn", "hidden": [8] }} }}"#,
        v("lc", "local_context"),
        v("ls", "local_surround"),
        v("gc", "global_context")
    );
    Model::init(&cfg, 3).unwrap()
}

/// The excerpt's frames untimed: taken at the model's rate, so a window is
/// the last T frames (as the recomputation below builds it).
fn frames() -> Vec<vitped::media::frames::Frame> {
    timed_frames()
        .into_iter()
        .map(|mut f| {
            f.time = None;
            f
        })
        .collect()
}

/// The excerpt's frames at their 10 fps.
fn timed_frames() -> Vec<vitped::media::frames::Frame> {
    let mut src = FrameSource::folder(&fixture("vtest-excerpt/img1")).unwrap();
    std::iter::from_fn(|| src.next_frame().unwrap()).collect()
}

#[test]
fn cached_slices_equal_whole_windows_at_a_camera_rate_that_is_not_the_models() {
    // At 10 fps a 30 fps window samples each frame's crops up to three
    // times, and its slices fall on other frames from push to push: the
    // cache must still give what recomputing every window gives.
    let model = visual_model();
    let tracks = Tracks::read(&fixture("vtest-excerpt/tracks.txt")).unwrap();
    let frames = timed_frames();
    assert_eq!(frames[1].time, Some(0.1));
    let mut runs = Vec::new();
    for cache_slices in [true, false] {
        let opts = StreamOptions {
            max_tracks: 3,
            cache_slices,
            ..StreamOptions::default()
        };
        let mut s = StreamingPredictor::new(&model, &Backend::cpu(), opts).unwrap();
        let mut got = Vec::new();
        for f in &frames {
            got.extend(s.push(f, tracks.at(f.index)).unwrap());
        }
        runs.push(got);
    }
    assert!(runs[0].len() > 40, "{} predictions", runs[0].len());
    assert_eq!(runs[0].len(), runs[1].len());
    for (a, b) in runs[0].iter().zip(&runs[1]) {
        assert_eq!((a.frame, &a.track), (b.frame, &b.track));
        assert!(
            (a.probability - b.probability).abs() < 1e-5,
            "{a:?} vs {b:?}"
        );
    }
}

/// One crop cut on the CPU from scratch.
fn crop(frame: &vitped::media::frames::Frame, input: VisualInput, b: [f64; 4]) -> Vec<f32> {
    let row = crop_row(input, b, 0, frame.width, frame.height, 32);
    let mut g = Graph::default();
    let f = g.input("f", vec![1, frame.height, frame.width, 3]);
    let t = g.constant("t", vec![1, CROP_ROW], Arc::new(row.encode().to_vec()));
    let y = g.temp("y", vec![1, 32, 32, 3]);
    g.push(CropResize {
        frames: f,
        table: t,
        y,
        frame_count: 1,
        height: frame.height,
        width: frame.width,
        crops: 1,
        size: 32,
    })
    .unwrap();
    let mut p = Backend::cpu().plan(&g, &[y]).unwrap();
    p.write_input(f, &frame.to_f32()).unwrap();
    p.run().unwrap();
    p.read(y).unwrap().to_vec()
}

#[test]
fn streaming_equals_recomputing_every_window_from_scratch() {
    let model = visual_model();
    let tracks = Tracks::read(&fixture("vtest-excerpt/tracks.txt")).unwrap();
    let frames = frames();
    let cases = [
        (Backend::cpu(), true),
        (Backend::gpu(gpu()), true),
        (Backend::cpu(), false),
    ];
    let mut submissions = Vec::new();
    for (backend, cache_slices) in cases {
        let opts = StreamOptions {
            max_tracks: 3,
            ego_action: 2,
            cache_slices,
            ..StreamOptions::default()
        };
        let mut s = StreamingPredictor::new(&model, &backend, opts).unwrap();
        let mut got = Vec::new();
        for f in &frames {
            got.extend(s.push(f, tracks.at(f.index)).unwrap());
        }
        assert!(got.len() > 40, "{} predictions", got.len());
        submissions.push(s.submissions());
        let mut reference = Session::new(&model, &Backend::cpu(), 1, &[]).unwrap();
        let mut worst = 0f32;
        for p in &got {
            // The track's last 6 frames, read again from the track file.
            let span: Vec<usize> = (p.frame - 5..=p.frame).collect();
            let boxes: Vec<[f64; 4]> = span
                .iter()
                .map(|&k| {
                    tracks
                        .at(k)
                        .iter()
                        .find(|d| d.track == p.track)
                        .expect("consecutive")
                        .bbox
                })
                .collect();
            let mut inputs = BTreeMap::new();
            let deltas: Vec<f32> = (1..6)
                .flat_map(|t| {
                    let mut v: Vec<f32> = (0..4)
                        .map(|k| (boxes[t][k] as f32) - (boxes[0][k] as f32))
                        .collect();
                    v.push(2.0);
                    v
                })
                .collect();
            inputs.insert("bbox".to_string(), Tensor::new(vec![1, 5, 5], deltas));
            for (name, input) in [
                ("lc", VisualInput::LocalContext),
                ("ls", VisualInput::LocalSurround),
                ("gc", VisualInput::GlobalContext),
            ] {
                let data: Vec<f32> = span
                    .iter()
                    .zip(&boxes)
                    .flat_map(|(&k, b)| crop(&frames[k - 1], input, *b))
                    .collect();
                inputs.insert(name.to_string(), Tensor::new(vec![1, 6, 32, 32, 3], data));
            }
            let want = reference.predict(&inputs).unwrap().probability[0];
            worst = worst.max((want - p.probability).abs());
        }
        assert!(
            worst < 1e-4,
            "{}: streaming vs recompute {worst:e}",
            backend.name()
        );
        eprintln!(
            "{} (slices cached: {cache_slices}): {} windows, worst |streaming - recompute| {worst:.1e}",
            backend.name(),
            got.len()
        );
    }
    // Cached slices cost their own submissions (one per frame and stream).
    assert!(submissions[0] > submissions[2], "{submissions:?}");
}

#[test]
fn a_frame_costs_one_model_submission() {
    let model =
        Model::load(&Path::new(ROOT).join("weights/bbox-only-jaad_all.safetensors")).unwrap();
    let tracks = Tracks::read(&fixture("vtest-excerpt/tracks.txt")).unwrap();
    let opts = StreamOptions {
        max_tracks: 32,
        ego_action: 0,
        cache_slices: true,
        ..StreamOptions::default()
    };
    let mut s = StreamingPredictor::new(&model, &Backend::gpu(gpu()), opts).unwrap();
    let mut frames_with_windows = 0;
    for f in frames() {
        let before = s.submissions();
        let n = s.push(&f, tracks.at(f.index)).unwrap().len();
        let used = s.submissions() - before;
        assert_eq!(
            used,
            usize::from(n > 0),
            "frame {}: {n} windows, {used} submissions",
            f.index
        );
        frames_with_windows += usize::from(n > 0);
    }
    assert!(frames_with_windows >= 20);
}

#[test]
fn a_video_through_ffmpeg_gives_what_its_frames_give() {
    // Encode the excerpt into a video, then predict from both.
    let video = tmp("excerpt.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "10", "-i"])
        .arg(fixture("vtest-excerpt/img1/%06d.jpg"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .arg(&video)
        .status()
        .expect("tests need the ffmpeg program (.ci/run installs it: apt-get install ffmpeg)");
    assert!(status.success());
    let run = |src: &str, path: &Path, out: &str| {
        let o = tmp(out);
        let (ok, _, err) = vitped(&[
            "predict",
            src,
            path.to_str().unwrap(),
            "--tracks",
            fixture("vtest-excerpt/tracks.txt").to_str().unwrap(),
            "--weights",
            &format!("{ROOT}/weights/bbox-only-jaad_all.safetensors"),
            "--out",
            o.to_str().unwrap(),
            "--no-overlay",
        ]);
        assert!(ok, "{err}");
        std::fs::read_to_string(o.join("predictions.csv")).unwrap()
    };
    let from_video = run("--video", &video, "from-video");
    let from_frames = run("--frames", &fixture("vtest-excerpt/img1"), "from-frames");
    // The box model reads only the tracks: the two must agree exactly.
    assert_eq!(from_video, from_frames);
    assert!(from_video.lines().count() > 40);
}
