//! A fuzz harness on stable Rust: a seeded mutator over valid files, fed to
//! the loaders and readers a user's files reach (safetensors models, configs,
//! input files, JAAD XML, detections, detector configs, track files (MOT,
//! CSV with headers, JAAD XML as tracks), detector files, frame images,
//! live streams (MPEG-TS and MJPEG through ffmpeg into the live reader)). Any panic is a failure; the input that caused it
//! is saved under `tests/fixtures/fuzz/<target>/` and replayed first on every
//! later run, so each crash ever found stays a regression case.
//!
//! Time per target: `VITPED_FUZZ_SECONDS` (default 12; the targets run in
//! parallel threads). An hour: `VITPED_FUZZ_SECONDS=900 cargo test --release
//! --test fuzz -- --nocapture`. Seed: `VITPED_FUZZ_SEED` (default 1).
//! Aborts (stack overflow, allocation failure) end the test process, which
//! fails the run as loudly; the printed seed and case number reproduce them.

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use vitped::config::{Config, Stream};
use vitped::rng::Rng;
use vitped::{Backend, Model, Session};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn budget() -> Duration {
    let s = std::env::var("VITPED_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(12.0);
    Duration::from_secs_f64(s.max(0.1))
}

fn seed() -> u64 {
    std::env::var("VITPED_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

/// Numbers that break careless size arithmetic.
const EXTREMES: &[&str] = &[
    "0",
    "-1",
    "1e39",
    "NaN",
    "inf",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "18446744073709551616",
    "9223372036854775808",
    "99999999999999999999999",
    "1000000000",
    "65536",
    "3e38",
    "-3e38",
];

fn below(rng: &mut Rng, n: usize) -> usize {
    (rng.next_u64() % n.max(1) as u64) as usize
}

/// One to four random edits of `data`.
fn mutate(rng: &mut Rng, data: &[u8]) -> Vec<u8> {
    let mut d = data.to_vec();
    for _ in 0..1 + below(rng, 4) {
        let at = below(rng, d.len() + 1);
        match below(rng, 8) {
            0 if !d.is_empty() => {
                let i = below(rng, d.len());
                d[i] ^= 1 << below(rng, 8);
            }
            1 if !d.is_empty() => {
                let i = below(rng, d.len());
                d[i] = [0u8, 0xff, b'"', b'<', b'>', b'9', b'{', b'-'][below(rng, 8)];
            }
            2 => d.truncate(at),
            3 if at < d.len() => {
                let n = below(rng, 64).min(d.len() - at);
                d.drain(at..at + n);
            }
            4 if !d.is_empty() => {
                let from = below(rng, d.len());
                let n = below(rng, 256).min(d.len() - from);
                let chunk: Vec<u8> = d[from..from + n].to_vec();
                d.splice(at..at, chunk);
            }
            5 | 6 => {
                // Replace a quoted value (XML attribute, JSON string) with an extreme number.
                let x = EXTREMES[below(rng, EXTREMES.len())].as_bytes();
                if let Some(q) = (at..d.len()).find(|&i| d[i] == b'"') {
                    let end = (q + 1..d.len()).find(|&i| d[i] == b'"').unwrap_or(d.len());
                    d.splice(q + 1..end, x.iter().copied());
                }
            }
            _ => {
                // Replace a run of digits with an extreme number.
                let start = (at..d.len())
                    .find(|&i| d[i].is_ascii_digit())
                    .unwrap_or(d.len());
                let end = (start..d.len())
                    .find(|&i| !d[i].is_ascii_digit() && d[i] != b'.')
                    .unwrap_or(d.len());
                let x = EXTREMES[below(rng, EXTREMES.len())].as_bytes();
                d.splice(start..end, x.iter().copied());
            }
        }
    }
    d
}

/// A rough parameter count, so that the harness only runs models that are
/// cheap to build (a valid config may legally ask for a gigabyte).
fn cheap(config: &Config) -> bool {
    config.members().iter().all(|m| {
        m.streams.iter().all(|s| match s {
            Stream::NonVisual(n) => n.layers * n.d_model * n.mlp_dim <= 1 << 16,
            Stream::Vivit(v) => {
                v.layers * v.d_model * v.mlp_dim <= 1 << 16
                    && v.image_size[0] * v.image_size[1] * m.frames <= 1 << 16
            }
        })
    })
}

struct Target {
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    run: fn(&[u8], &Path),
}

fn model_file(bytes: &[u8], scratch: &Path) {
    let p = scratch.join("model.safetensors");
    std::fs::write(&p, bytes).unwrap();
    if let Ok(m) = Model::load(&p) {
        if cheap(&m.config) {
            let inputs = vitped::model::presets::synthetic_inputs(&m, 2, 1);
            if let Ok(mut s) = Session::new(&m, &Backend::cpu(), 2, &[]) {
                let _ = s.predict(&inputs);
            }
        }
    }
}

fn config(bytes: &[u8], _: &Path) {
    let text = String::from_utf8_lossy(bytes);
    if let Ok(c) = Config::parse(&text) {
        if cheap(&c) {
            let _ = Model::init(&text, 0).map(|m| m.graph(3).map(|g| g.flops()));
        }
    }
}

fn inputs(bytes: &[u8], scratch: &Path) {
    let p = scratch.join("inputs.safetensors");
    std::fs::write(&p, bytes).unwrap();
    let model = Path::new(ROOT).join("weights/nonvisual-jaad_all.safetensors");
    let m = Model::load(&model).unwrap();
    if let Ok(f) = vitped::io::read(&p) {
        if let Ok(mut s) = Session::new(&m, &Backend::cpu(), 4, &[]) {
            let _ = s.predict(&f.tensors);
        }
    }
}

/// One XML file of one video (the first byte picks which), the others as
/// shipped; the reader sees them as a JAAD folder.
const VIDEO: &str = "video_0092";
const JAAD_FILES: [&str; 3] = [
    "annotations/video_0092.xml",
    "annotations_vehicle/video_0092_vehicle.xml",
    "annotations_attributes/video_0092_attributes.xml",
];

fn jaad_xml(bytes: &[u8], scratch: &Path) {
    let which = bytes.first().map_or(0, |b| *b as usize % 3);
    for (i, file) in JAAD_FILES.iter().enumerate() {
        let p = scratch.join(file);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        let content = if i == which {
            bytes.get(1..).unwrap_or_default().to_vec()
        } else {
            read(Path::new("tests/fixtures/jaad-excerpt").join(file))
        };
        std::fs::write(p, content).unwrap();
    }
    if let Ok(v) = vitped::data::jaad::read_video(scratch, VIDEO) {
        let specs = vitped::data::features::default_specs();
        for subset in [
            vitped::data::sequences::Subset::All,
            vitped::data::sequences::Subset::Beh,
        ] {
            let ws = vitped::data::sequences::video_windows(&v, subset);
            let _ = vitped::data::features::stream_inputs(&ws, &specs);
        }
    }
}

/// The scene or the appearance file of one video (the first byte picks
/// which), everything else as shipped.
const CONTEXT_FILES: [&str; 2] = [
    "annotations_traffic/video_0092_traffic.xml",
    "annotations_appearance/video_0092_appearance.xml",
];

fn context_xml(bytes: &[u8], scratch: &Path) {
    let which = bytes.first().map_or(0, |b| *b as usize % 2);
    for file in JAAD_FILES.iter().chain(&CONTEXT_FILES) {
        let p = scratch.join(file);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        let content = if *file == CONTEXT_FILES[which] {
            bytes.get(1..).unwrap_or_default().to_vec()
        } else {
            read(Path::new("tests/fixtures/jaad-excerpt").join(file))
        };
        std::fs::write(p, content).unwrap();
    }
    if let Ok(v) = vitped::data::jaad::read_video_with_context(scratch, VIDEO) {
        let spec = vitped::data::features::FeatureSpec {
            stream: "nonvisual".into(),
            features: vec![
                vitped::config::Feature::Bbox,
                vitped::config::Feature::TrafficLight,
                vitped::config::Feature::RoadType,
                vitped::config::Feature::Orientation,
                vitped::config::Feature::Carrying,
            ],
            normalize: true,
            speed: vitped::config::SpeedEncoding::Code,
        };
        let ws = vitped::data::sequences::video_windows(&v, vitped::data::sequences::Subset::All);
        let _ = vitped::data::features::stream_inputs(&ws, &[spec]);
    }
}

/// A MOTChallenge detection file through the reader and the tracker.
fn detections(bytes: &[u8], scratch: &Path) {
    let p = scratch.join("det.txt");
    std::fs::write(&p, bytes).unwrap();
    if let Ok(d) = vitped::perception::tracks::Tracks::read_detections(&p) {
        let _ = vitped::perception::tracker::track_all(&d, Default::default());
    }
}

/// A track file by its first byte: 0 MOTChallenge, 1 CSV with a header, 2
/// JAAD annotations (beside the excerpt's other files of that video); read,
/// then held against a 768x576 frame of 40 frames.
fn track_file(bytes: &[u8], scratch: &Path) {
    let Some((&kind, body)) = bytes.split_first() else {
        return;
    };
    let p = match kind % 3 {
        0 => scratch.join("tracks.txt"),
        1 => scratch.join("tracks.csv"),
        _ => {
            let dir = scratch.join("jaad");
            for (sub, suffix) in [
                ("annotations_attributes", "_attributes"),
                ("annotations_appearance", "_appearance"),
                ("annotations_traffic", "_traffic"),
            ] {
                let _ = std::fs::create_dir_all(dir.join(sub));
                let from = Path::new(ROOT).join(format!(
                    "tests/fixtures/jaad-excerpt/{sub}/video_0092{suffix}.xml"
                ));
                let _ = std::fs::copy(from, dir.join(sub).join(format!("video_0092{suffix}.xml")));
            }
            let _ = std::fs::create_dir_all(dir.join("annotations"));
            dir.join("annotations/video_0092.xml")
        }
    };
    std::fs::write(&p, body).unwrap();
    if let Ok(t) = vitped::perception::tracks::Tracks::read(&p) {
        let _ = t.check_against(&p, [768, 576], Some(40));
    }
}

/// A vitped-detector-1 file through the loader, then its graph at a small frame.
fn detector_file(bytes: &[u8], scratch: &Path) {
    let p = scratch.join("detector.safetensors");
    std::fs::write(&p, bytes).unwrap();
    if let Ok(d) = vitped::perception::detector::Detector::load(&p) {
        let _ = d.graph(1, [48, 64]);
    }
}

/// An image file as a frame (its extension by its first bytes).
fn frame_image(bytes: &[u8], scratch: &Path) {
    let ext = if bytes.starts_with(b"\x89PNG") {
        "png"
    } else {
        "jpg"
    };
    let p = scratch.join(format!("frame.{ext}"));
    std::fs::write(&p, bytes).unwrap();
    let _ = vitped::media::frames::Frame::read(&p, 1);
}

/// Small images of every colour type a camera tool writes, PNG and JPEG,
/// and a PNG header that claims 100000x100000 pixels.
fn image_seeds() -> Vec<Vec<u8>> {
    use image::{DynamicImage, ImageFormat};
    let rgb = image::RgbImage::from_fn(24, 16, |x, y| image::Rgb([x as u8 * 9, y as u8 * 13, 77]));
    let base = DynamicImage::ImageRgb8(rgb);
    let mut out = Vec::new();
    for img in [
        base.clone(),
        DynamicImage::ImageLuma8(base.to_luma8()),
        DynamicImage::ImageLumaA8(base.to_luma_alpha8()),
        DynamicImage::ImageRgba8(base.to_rgba8()),
        DynamicImage::ImageRgb16(base.to_rgb16()),
    ] {
        let mut png = std::io::Cursor::new(Vec::new());
        img.write_to(&mut png, ImageFormat::Png).unwrap();
        out.push(png.into_inner());
    }
    for img in [base.clone(), DynamicImage::ImageLuma8(base.to_luma8())] {
        let mut jpg = std::io::Cursor::new(Vec::new());
        img.write_to(&mut jpg, ImageFormat::Jpeg).unwrap();
        out.push(jpg.into_inner());
    }
    let mut huge = out[0].clone();
    // IHDR's width and height follow the 8-byte signature, length and type.
    huge[16..24].copy_from_slice(&[0, 1, 0x86, 0xA0, 0, 1, 0x86, 0xA0]);
    out.push(huge);
    out
}

/// The shipped detector, loaded once: mutated configs are built against its tensors.
fn shipped_detector() -> &'static vitped::perception::detector::Detector {
    static DET: std::sync::OnceLock<vitped::perception::detector::Detector> =
        std::sync::OnceLock::new();
    DET.get_or_init(|| {
        vitped::perception::detector::Detector::load(
            &Path::new(ROOT).join(vitped::perception::detector::SHIPPED),
        )
        .unwrap()
    })
}

/// A detector config through the parser, then the graph builder at a small frame.
fn detector_config(bytes: &[u8], _: &Path) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    if let Ok(cfg) = vitped::perception::detector::DetectorConfig::parse(text) {
        let det = shipped_detector();
        let _ = vitped::perception::detector::graph::build(&cfg, det.tensors(), 1, [48, 64]);
    }
}

fn read(p: impl AsRef<Path>) -> Vec<u8> {
    std::fs::read(Path::new(ROOT).join(p)).unwrap()
}

/// A small valid inputs file, written to a scratch path and read back as bytes.
fn inputs_seed() -> Vec<u8> {
    let mut inputs_seed = BTreeMap::new();
    inputs_seed.insert(
        "nonvisual".to_string(),
        vitped::io::tensor::Tensor::new(
            vec![2, 15, 11],
            (0..330).map(|i| i as f32 * 0.01).collect(),
        ),
    );
    let inputs_path = std::env::temp_dir().join(format!(
        "vitped-fuzz-seed-{}-{:?}.safetensors",
        std::process::id(),
        std::thread::current().id()
    ));
    vitped::io::write(&inputs_path, &inputs_seed, Default::default()).unwrap();
    let inputs_bytes = std::fs::read(&inputs_path).unwrap();
    let _ = std::fs::remove_file(&inputs_path);
    inputs_bytes
}

/// Every shipped model config, as bytes.
fn config_seeds() -> Vec<Vec<u8>> {
    std::fs::read_dir(Path::new(ROOT).join("weights/configs"))
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect()
}

/// The excerpt's JAAD `files`, each behind its index as the kind byte.
fn excerpt_seeds(files: &[&str]) -> Vec<Vec<u8>> {
    files
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let mut b = vec![i as u8];
            b.extend(read(Path::new("tests/fixtures/jaad-excerpt").join(f)));
            b
        })
        .collect()
}

fn targets() -> Vec<Target> {
    let inputs_bytes = inputs_seed();
    let configs = config_seeds();
    let xml = excerpt_seeds(&JAAD_FILES);
    vec![
        Target {
            name: "model_file",
            seeds: vec![
                read("weights/bbox-only-jaad_all.safetensors"),
                read("tests/fixtures/golden/nonvisual_f16.safetensors"),
                read("tests/fixtures/golden/ensemble.safetensors"),
                read("tests/fixtures/golden/nv_ft_learned_cls_gelu_both_tanh.safetensors"),
            ],
            run: model_file,
        },
        Target {
            name: "config",
            seeds: configs,
            run: config,
        },
        Target {
            name: "inputs",
            seeds: vec![inputs_bytes],
            run: inputs,
        },
        Target {
            name: "jaad_xml",
            seeds: xml,
            run: jaad_xml,
        },
        Target {
            name: "context_xml",
            seeds: excerpt_seeds(&CONTEXT_FILES),
            run: context_xml,
        },
        Target {
            name: "detections",
            seeds: vec![
                read("tests/fixtures/mot/TUD-Campus/gt.txt"),
                read("tests/fixtures/mot/TUD-Stadtmitte/test.txt"),
            ],
            run: detections,
        },
        Target {
            name: "detector_config",
            seeds: vec![shipped_detector_config()],
            run: detector_config,
        },
        Target {
            name: "track_file",
            seeds: track_seeds(),
            run: track_file,
        },
        Target {
            name: "detector_file",
            seeds: vec![read(vitped::perception::detector::SHIPPED)],
            run: detector_file,
        },
        Target {
            name: "frame_image",
            seeds: image_seeds(),
            run: frame_image,
        },
    ]
}

/// MOT tracks, the same as CSV with a header, and JAAD annotations, each
/// behind its kind byte.
fn track_seeds() -> Vec<Vec<u8>> {
    let mot = read("tests/fixtures/vtest-excerpt/tracks.txt");
    let mut csv = b"frame,id,left,top,width,height,score\n".to_vec();
    csv.extend(&mot);
    let xml = read("tests/fixtures/jaad-excerpt/annotations/video_0092.xml");
    [(0u8, mot), (1, csv), (2, xml)]
        .into_iter()
        .map(|(k, b)| std::iter::once(k).chain(b).collect())
        .collect()
}

fn shipped_detector_config() -> Vec<u8> {
    let f = vitped::io::read(&Path::new(ROOT).join(vitped::perception::detector::SHIPPED)).unwrap();
    f.metadata["config"].clone().into_bytes()
}

/// The regression cases of a target, replayed before any new case.
fn regressions(name: &str) -> Vec<PathBuf> {
    let dir = Path::new(ROOT).join("tests/fixtures/fuzz").join(name);
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// Where the case being run is kept, so that one which aborts the process
/// (stack overflow, allocation failure) survives it: the next run finds it,
/// saves it as a regression case and fails.
fn pending_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fuzz-{name}.pending"))
}

fn fuzz(t: &Target) {
    let pending = pending_path(t.name);
    if let Ok(bytes) = std::fs::read(&pending) {
        let dir = Path::new(ROOT).join("tests/fixtures/fuzz").join(t.name);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(format!("aborted-{}.bin", bytes.len()));
        std::fs::write(&p, &bytes).unwrap();
        let _ = std::fs::remove_file(&pending);
        panic!(
            "{}: the last run aborted on the input now saved as {}",
            t.name,
            p.display()
        );
    }
    let scratch =
        std::env::temp_dir().join(format!("vitped-fuzz-{}-{}", t.name, std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let quiet = |f: &dyn Fn()| catch_unwind(AssertUnwindSafe(f)).is_ok();
    for case in regressions(t.name) {
        let bytes = std::fs::read(&case).unwrap();
        assert!(
            quiet(&|| (t.run)(&bytes, &scratch)),
            "regression case {} panics again",
            case.display()
        );
    }
    let mut rng = Rng::new(seed() ^ t.name.len() as u64);
    let start = Instant::now();
    let mut cases = 0u64;
    let mut found = Vec::new();
    while start.elapsed() < budget() {
        let base = &t.seeds[below(&mut rng, t.seeds.len())];
        let bytes = mutate(&mut rng, base);
        cases += 1;
        std::fs::write(&pending, &bytes).unwrap();
        if !quiet(&|| (t.run)(&bytes, &scratch)) {
            let dir = Path::new(ROOT).join("tests/fixtures/fuzz").join(t.name);
            std::fs::create_dir_all(&dir).unwrap();
            let p = dir.join(format!("seed{}-case{cases}.bin", seed()));
            std::fs::write(&p, &bytes).unwrap();
            found.push(p);
        }
    }
    eprintln!(
        "fuzz {}: {cases} cases in {:.1} s, {} regression cases replayed, {} panics",
        t.name,
        start.elapsed().as_secs_f64(),
        regressions(t.name).len() - found.len(),
        found.len()
    );
    let _ = std::fs::remove_dir_all(&scratch);
    let _ = std::fs::remove_file(&pending);
    assert!(
        found.is_empty(),
        "{}: inputs that panic, saved as regression cases: {found:?}",
        t.name
    );
}

#[test]
fn fuzz_model_files() {
    fuzz(&targets().remove(0));
}

#[test]
fn fuzz_configs() {
    fuzz(&targets().remove(1));
}

#[test]
fn fuzz_input_files() {
    fuzz(&targets().remove(2));
}

#[test]
fn fuzz_jaad_xml() {
    fuzz(&targets().remove(3));
}

#[test]
fn fuzz_context_xml() {
    fuzz(&targets().remove(4));
}

#[test]
fn fuzz_detection_files() {
    fuzz(&targets().remove(5));
}

#[test]
fn fuzz_detector_configs() {
    fuzz(&targets().remove(6));
}

#[test]
fn fuzz_track_files() {
    fuzz(&targets().remove(7));
}

#[test]
fn fuzz_detector_files() {
    fuzz(&targets().remove(8));
}

#[test]
fn fuzz_frame_images() {
    fuzz(&targets().remove(9));
}

/// The live reader on a named pipe (no pacing, no probe ahead): mutated
/// MPEG-TS and MJPEG bytes through ffmpeg into [`vitped::media::live::Live`],
/// read to their end. A panic on the reader's own threads counts too.
fn live_stream(bytes: &[u8], scratch: &Path) {
    use std::os::unix::fs::OpenOptionsExt;
    let fifo = scratch.join("camera");
    let _ = std::fs::remove_file(&fifo);
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid path for mkfifo.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let (path, data) = (fifo.clone(), bytes.to_vec());
    let writer = std::thread::spawn(move || {
        // ffmpeg may refuse the input before it opens the pipe: never wait on it for long.
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(&path);
            if let Ok(mut f) = f {
                for chunk in data.chunks(4096) {
                    while let Err(e) = std::io::Write::write_all(&mut f, chunk) {
                        if e.kind() != std::io::ErrorKind::WouldBlock || t0.elapsed().as_secs() > 20
                        {
                            return;
                        }
                        std::thread::sleep(Duration::from_millis(2));
                    }
                }
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    });
    let opts = vitped::media::live::LiveOptions {
        realtime: false,
        stall_timeout: Duration::from_secs(2),
        queue: 2,
    };
    if let Ok(mut live) = vitped::media::live::Live::open(fifo.to_str().unwrap(), opts) {
        while let Ok(Some(_)) = live.next_frame() {}
        let _ = live.warnings();
    }
    writer.join().unwrap();
}

/// Small streams a camera tool sends: MPEG-TS (MPEG-2 video) and MJPEG of
/// five excerpt frames at 160x120.
fn stream_seeds() -> Vec<Vec<u8>> {
    let enc = |codec: &[&str]| {
        let o = std::process::Command::new("ffmpeg")
            .args(["-v", "error", "-framerate", "10", "-i"])
            .arg(Path::new(ROOT).join("tests/fixtures/vtest-excerpt/img1/%06d.jpg"))
            .args(["-frames:v", "5", "-vf", "scale=160:120"])
            .args(codec)
            .arg("-")
            .output()
            .expect("ffmpeg makes the stream seeds");
        assert!(o.status.success());
        o.stdout
    };
    vec![
        enc(&["-c:v", "mpeg2video", "-f", "mpegts"]),
        enc(&["-c:v", "mjpeg", "-f", "mjpeg"]),
    ]
}

#[test]
fn fuzz_live_streams() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static PANICS: AtomicUsize = AtomicUsize::new(0);
    let before = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        PANICS.fetch_add(1, Ordering::SeqCst);
        before(info);
    }));
    fuzz(&Target {
        name: "live_stream",
        seeds: stream_seeds(),
        run: live_stream,
    });
    assert_eq!(
        PANICS.load(Ordering::SeqCst),
        0,
        "a thread of the live reader panicked"
    );
}
