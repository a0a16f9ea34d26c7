//! The pixel side's readers tell the truth: text or a missing path is not a
//! video, a damaged or short video is said (an error with `--strict`), a
//! truncated JPEG or a header over the size limit is refused naming the
//! file; and the messages a user meets first have one prefix and a hint.

mod common;

use std::path::{Path, PathBuf};

use common::{fails_with, s, tmp, vitped, Tmp};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn fixture(p: &str) -> PathBuf {
    Path::new(ROOT).join("tests/fixtures").join(p)
}

fn tracks() -> String {
    fixture("vtest-excerpt/tracks.txt")
        .to_str()
        .unwrap()
        .to_string()
}

/// `predict --video V` with the excerpt's tracks, on the CPU, no overlays.
fn predict_video(v: &Path, extra: &[&str]) -> (bool, String, String) {
    let out = tmp("out");
    let mut args = vec!["predict", "--backend", "cpu", "--video", s(v), "--tracks"];
    let t = tracks();
    args.push(&t);
    args.extend_from_slice(&["--no-overlay", "--out", s(&out)]);
    args.extend_from_slice(extra);
    vitped(&args)
}

/// The excerpt's 40 frames as an MJPEG AVI (its frame count in the header),
/// cut to `keep` of its bytes.
fn avi(keep: f64) -> Tmp {
    let v = tmp("clip.avi");
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-framerate", "10", "-i"])
        .arg(fixture("vtest-excerpt/img1/%06d.jpg"))
        .args(["-c:v", "mjpeg", "-q:v", "5"])
        .arg(&*v)
        .status()
        .unwrap();
    assert!(st.success());
    let bytes = std::fs::read(&v).unwrap();
    let n = (bytes.len() as f64 * keep) as usize;
    std::fs::write(&v, &bytes[..n]).unwrap();
    v
}

#[test]
fn text_and_missing_paths_are_not_videos() {
    let (ok, _, err) = predict_video(Path::new(&tracks()), &[]);
    assert!(
        !ok && err.contains("`tty`") && err.contains("--frames"),
        "{err}"
    );
    let (ok, _, err) = predict_video(Path::new("/no/such/clip.mp4"), &[]);
    assert!(!ok && err.contains("does not exist"), "{err}");
    let out = tmp("o");
    fails_with(
        &["predict", "--frames", "/no/such/frames", "--out", s(&out)],
        &["/no/such/frames does not exist"],
    );
    fails_with(
        &["detect", "--video", &tracks(), "--out", s(&tmp("d.txt"))],
        &["`tty`"],
    );
}

#[test]
fn a_truncated_video_is_said_and_refused_when_strict() {
    let whole = avi(1.0);
    let (ok, _, err) = predict_video(&whole, &["--strict"]);
    assert!(ok && !err.contains("warning"), "{err}");
    let cut = avi(0.6);
    let (ok, _, err) = predict_video(&cut, &[]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning") && err.contains("of the 40 frames the file announces"),
        "{err}"
    );
    let (ok, _, err) = predict_video(&cut, &["--strict"]);
    assert!(!ok && err.contains("(--strict)"), "{err}");
    // The header and no frame: cut where the frames (`movi`) begin.
    let header = avi(1.0);
    let bytes = std::fs::read(&header).unwrap();
    let movi = bytes.windows(4).position(|w| w == b"movi").unwrap() + 4;
    std::fs::write(&header, &bytes[..movi]).unwrap();
    let (ok, _, err) = predict_video(&header, &[]);
    assert!(!ok && err.contains("no frame could be decoded"), "{err}");
}

#[test]
fn a_truncated_jpeg_in_a_folder_is_named() {
    let dir = tmp("frames");
    std::fs::create_dir_all(&*dir).unwrap();
    for i in 1..=3 {
        let src = fixture(&format!("vtest-excerpt/img1/{i:06}.jpg"));
        std::fs::copy(src, dir.join(format!("{i:06}.jpg"))).unwrap();
    }
    let bad = dir.join("000002.jpg");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let out = tmp("o");
    fails_with(
        &[
            "predict",
            "--backend",
            "cpu",
            "--frames",
            s(&dir),
            "--tracks",
            &tracks(),
            "--out",
            s(&out),
        ],
        &["000002.jpg", "truncated"],
    );
}

/// CRC-32 (IEEE) as PNG chunks carry it.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

#[test]
fn a_header_over_the_size_limit_is_refused_before_decoding() {
    // A PNG that claims 100000x100000 pixels (30 GB decoded) and holds none.
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend(100_000u32.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc32(&ihdr).to_be_bytes());
    for chunk in [&b"IDAT"[..], &b"IEND"[..]] {
        png.extend(0u32.to_be_bytes());
        png.extend(chunk);
        png.extend(crc32(chunk).to_be_bytes());
    }
    let dir = tmp("huge");
    std::fs::create_dir_all(&*dir).unwrap();
    std::fs::write(dir.join("000001.png"), png).unwrap();
    let e = vitped::media::frames::Frame::read(&dir.join("000001.png"), 1)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("000001.png") && e.contains("100000×100000"),
        "{e}"
    );
}

#[test]
fn first_messages_have_one_prefix_and_a_hint() {
    let cfg =
        include_str!("../weights/configs/bbox-only.json").replace("\"mlp_dim\"", "\"mlp_dims\"");
    let c = tmp("typo.json");
    std::fs::write(&c, cfg).unwrap();
    let err = fails_with(
        &["init", "--config", s(&c), "--out", s(&tmp("m.safetensors"))],
        &[
            "line 7",
            "unknown field `mlp_dims`",
            "did you mean `mlp_dim`?",
        ],
    );
    assert_eq!(err.matches("config:").count(), 1, "{err}");
    let err = fails_with(
        &[
            "run",
            "--weights",
            "weights/bbox-only-jaad_all.safetensors",
            "--inputs",
            "x",
            "--batch",
            "100000000",
        ],
        &["--batch: 100000000, over the limit"],
    );
    assert_eq!(err.matches("--batch").count(), 1, "{err}");
    let png = tmp("photo.safetensors");
    std::fs::copy(fixture("detector/frame000040.png"), &png).unwrap();
    fails_with(&["inspect", s(&png)], &["is a PNG image, not a model"]);
    let out = tmp("o");
    fails_with(
        &[
            "predict",
            "--frames",
            s(&fixture("vtest-excerpt/img1")),
            "--weights",
            "weights/nanodet-g-416.safetensors",
            "--out",
            s(&out),
        ],
        &["is a detector", "pass it as --detector"],
    );
    fails_with(
        &[
            "predict",
            "--frames",
            s(&fixture("vtest-excerpt/img1")),
            "--detector",
            "weights/bbox-only-jaad_all.safetensors",
            "--out",
            s(&out),
        ],
        &["not a detector", "--weights"],
    );
}

#[test]
fn outputs_and_tools_are_checked_before_the_work() {
    let out = tmp("o");
    let video = tmp("v.mp4");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
        .args([
            "predict",
            "--backend",
            "cpu",
            "--frames",
            s(&fixture("vtest-excerpt/img1")),
        ])
        .args([
            "--tracks",
            &tracks(),
            "--out",
            s(&out),
            "--video-out",
            s(&video),
        ])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("--video-out needs the `ffmpeg` program"),
        "{err}"
    );
    assert!(!out.exists(), "nothing was written before the check");
    let file = tmp("a-file");
    std::fs::write(&file, "x").unwrap();
    let start = std::time::Instant::now();
    fails_with(
        &["demo", "--backend", "cpu", "--out", s(&file)],
        &["is a file"],
    );
    assert!(
        start.elapsed().as_secs_f64() < 5.0,
        "refused before the demo ran"
    );
    fails_with(
        &[
            "detect",
            "--frames",
            s(&fixture("vtest-excerpt/img1")),
            "--out",
            s(&tmp("no/such/dir/d.txt")),
        ],
        &["does not exist"],
    );
}
