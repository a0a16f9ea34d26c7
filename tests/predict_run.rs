//! `vitped predict` as a new user runs it: frames named as ffmpeg names
//! them, CSV tracks with their own header, tracks of another video, saved
//! inputs that replay, output folders owned by one run, a video that is
//! whole or absent, Ctrl-C, the source's frame rate, the end-to-end time, a
//! batch fitted to the adapter, JSON rows and a per-track summary, and the
//! notices a user needs.

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::{s, tmp, vitped, Tmp};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// The shipped box model, for runs that test what a model without pose
/// does (the default model reads orientation, so it runs the pose estimator).
const BOX_MODEL: &str = "weights/bbox-only-jaad_all.safetensors";

fn fixture(p: &str) -> PathBuf {
    Path::new(ROOT).join("tests/fixtures").join(p)
}

fn frames() -> String {
    fixture("vtest-excerpt/img1").to_str().unwrap().to_string()
}

fn tracks() -> String {
    fixture("vtest-excerpt/tracks.txt")
        .to_str()
        .unwrap()
        .to_string()
}

/// `predict --backend cpu` with `extra`; (ok, stdout, stderr).
fn predict(out: &Path, extra: &[&str]) -> (bool, String, String) {
    let mut args = vec!["predict", "--backend", "cpu", "--out", s(out)];
    args.extend_from_slice(extra);
    vitped(&args)
}

/// `predictions.csv` as (frame, track, probability) rows.
fn rows(out: &Path) -> Vec<(usize, String, f32)> {
    let text = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].to_string(),
                f[2].parse().unwrap(),
            )
        })
        .collect()
}

/// The excerpt's first `n` frames copied as `frame_1.jpg` ... (ffmpeg's `%d`).
fn unpadded_frames(n: usize) -> Tmp {
    let dir = tmp("unpadded");
    std::fs::create_dir_all(&*dir).unwrap();
    for i in 1..=n {
        let src = fixture(&format!("vtest-excerpt/img1/{i:06}.jpg"));
        std::fs::copy(src, dir.join(format!("frame_{i}.jpg"))).unwrap();
    }
    dir
}

#[test]
fn frames_named_without_zero_padding_are_taken_in_counting_order() {
    let padded = tmp("padded");
    // The copy has no ../seqinfo.ini: both runs are told the excerpt's rate.
    let fps = ["--fps", "10"];
    let (ok, _, err) = predict(
        &padded,
        &[&["--frames", &frames(), "--tracks", &tracks()][..], &fps].concat(),
    );
    assert!(ok, "{err}");
    let dir = unpadded_frames(40);
    let out = tmp("unpadded-out");
    let (ok, _, err) = predict(
        &out,
        &[&["--frames", s(&dir), "--tracks", &tracks()][..], &fps].concat(),
    );
    assert!(ok, "{err}");
    assert_eq!(rows(&out), rows(&padded));
    assert!(rows(&out).len() > 40);
}

#[test]
fn csv_tracks_are_read_by_their_header() {
    let mot = std::fs::read_to_string(tracks()).unwrap();
    // The same boxes as `left,top,width,height` with the columns reordered.
    let mut csv = String::from("track,frame,width,height,left,top\n");
    for l in mot.lines() {
        let f: Vec<&str> = l.split(',').collect();
        csv.push_str(&format!(
            "{},{},{},{},{},{}\n",
            f[1], f[0], f[4], f[5], f[2], f[3]
        ));
    }
    let file = tmp("tracks.csv");
    std::fs::write(&file, csv).unwrap();
    let (a, b) = (tmp("mot"), tmp("csv"));
    assert!(predict(&a, &["--frames", &frames(), "--tracks", &tracks()]).0);
    let (ok, _, err) = predict(&b, &["--frames", &frames(), "--tracks", s(&file)]);
    assert!(ok, "{err}");
    assert_eq!(rows(&a), rows(&b));
    std::fs::write(&file, "frame,track,x,y,w,h\n1,a,1,2,3,4\n").unwrap();
    let (ok, _, err) = predict(&tmp("bad"), &["--frames", &frames(), "--tracks", s(&file)]);
    assert!(
        !ok && err.contains("`x`") && err.contains("left,top,width,height"),
        "{err}"
    );
}

#[test]
fn tracks_of_another_video_are_refused_and_no_prediction_is_explained() {
    // JAAD's boxes are in 1920x1080 frames; the excerpt's are 768x576.
    let xml = fixture("jaad-excerpt/annotations/video_0092.xml");
    let (ok, _, err) = predict(&tmp("jaad"), &["--frames", &frames(), "--tracks", s(&xml)]);
    assert!(
        !ok && err.contains("768×576") && err.contains("wholly outside"),
        "{err}"
    );
    let late = tmp("late.txt");
    std::fs::write(&late, "100,1,10,10,20,40\n101,1,10,10,20,40\n").unwrap();
    let (ok, _, err) = predict(&tmp("late"), &["--frames", &frames(), "--tracks", s(&late)]);
    assert!(
        !ok && err.contains("after the source's last frame (40)"),
        "{err}"
    );
    let out = tmp("stride");
    let args = [
        "--frames",
        &frames(),
        "--tracks",
        &tracks(),
        "--stride",
        "1000000",
    ];
    let (ok, _, err) = predict(&out, &args);
    assert!(ok, "{err}");
    assert!(
        err.contains("no prediction: with --stride 1000000, 1 of the 40 frames"),
        "{err}"
    );
}

/// A model with one visual stream of `arch` (and a box stream), initialised.
fn visual_model(arch: &str, image: usize, tubelet: [usize; 3], frames: usize) -> Tmp {
    let extra = if arch == "factorised" {
        r#", "temporal_layers": 1"#
    } else {
        ""
    };
    let cfg = format!(
        r#"{{ "format": "vitped-1", "frames": {frames}, "streams": [
            {{ "kind": "nonvisual", "name": "bbox", "features": ["bbox"], "d_model": 8, "heads": 2, "layers": 1, "mlp_dim": 8 }},
            {{ "kind": "vivit", "name": "local_context", "input": "local_context", "image_size": [{image}, {image}],
               "tubelet": {tubelet:?}, "arch": "{arch}", "d_model": 16, "heads": 2, "mlp_dim": 16, "layers": 1{extra} }} ],
            "fusion": {{ "kind": "concat_ffn", "hidden": [8] }} }}"#
    );
    let c = tmp("visual.json");
    std::fs::write(&c, cfg).unwrap();
    let m = tmp("visual.safetensors");
    let (ok, _, err) = vitped(&["init", "--config", s(&c), "--out", s(&m)]);
    assert!(ok, "{err}");
    m
}

/// predict → --save-inputs → `vitped run` on `backend`: the same
/// probabilities within `tol`, and the file holds crops, not slices.
fn saved_inputs_replay(arch: &str, backend: &str, tol: f32) {
    let m = visual_model(arch, 32, [2, 8, 8], 6);
    let (out, saved) = (tmp("out"), tmp("inputs.safetensors"));
    let args = [
        "predict",
        "--backend",
        backend,
        "--frames",
        &frames(),
        "--tracks",
        &tracks(),
        "--weights",
        s(&m),
        "--out",
        s(&out),
        "--save-inputs",
        s(&saved),
        "--no-overlay",
    ];
    let (ok, _, err) = vitped(&args);
    assert!(ok, "{err}");
    let file = vitped::io::read(&saved).unwrap();
    assert_eq!(file.tensors["local_context"].shape[1..], [6, 32, 32, 3]);
    assert!(
        file.tensors.keys().all(|k| !k.ends_with(".slices")),
        "{:?}",
        file.tensors.keys()
    );
    let run = [
        "run",
        "--backend",
        backend,
        "--weights",
        s(&m),
        "--inputs",
        s(&saved),
        "--format",
        "csv",
    ];
    let (ok, text, err) = vitped(&run);
    assert!(ok, "{err}");
    let replayed: Vec<f32> = text
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    let predicted = rows(&out);
    assert_eq!(replayed.len(), predicted.len());
    assert!(!predicted.is_empty());
    for (r, p) in replayed.iter().zip(&predicted) {
        assert!((r - p.2).abs() <= tol, "{arch} on {backend}: {r} vs {p:?}");
    }
}

#[test]
fn saved_inputs_of_a_factorised_model_replay_on_the_cpu() {
    saved_inputs_replay("factorised", "cpu", 1e-5);
}

#[test]
fn saved_inputs_of_a_spatiotemporal_model_replay_on_the_cpu() {
    saved_inputs_replay("spatiotemporal", "cpu", 1e-5);
}

#[test]
fn saved_inputs_replay_on_the_gpu() {
    saved_inputs_replay("factorised", "gpu", 1e-4);
    saved_inputs_replay("spatiotemporal", "gpu", 1e-4);
}

fn overlays(out: &Path) -> usize {
    std::fs::read_dir(out.join("overlay")).map_or(0, |d| d.count())
}

fn video_frames(v: &Path) -> (usize, String) {
    let o = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
        ])
        .args(["stream=nb_read_frames,avg_frame_rate", "-of", "csv=p=0"])
        .arg(v)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).trim().to_string();
    let (rate, n) = text.split_once(',').unwrap();
    (n.parse().unwrap(), rate.to_string())
}

#[test]
fn each_run_owns_its_output_folder_and_its_video() {
    let out = tmp("owned");
    let video = tmp("owned.mp4");
    let (ok, _, err) = predict(&out, &["--frames", &frames()]);
    assert!(ok, "{err}");
    assert_eq!(overlays(&out), 40);
    assert!(out.join("detections.txt").exists());
    let short = unpadded_frames(20);
    let again = [
        "--frames",
        s(&short),
        "--tracks",
        &tracks(),
        "--video-out",
        s(&video),
    ];
    let (ok, _, err) = predict(&out, &again);
    assert!(!ok && err.contains("--overwrite"), "{err}");
    let mut over = again.to_vec();
    over.push("--overwrite");
    let (ok, _, err) = predict(&out, &over);
    assert!(ok, "{err}");
    assert_eq!(overlays(&out), 20);
    assert!(
        !out.join("detections.txt").exists(),
        "stale detections stay"
    );
    // 20 frames at the excerpt's 10 fps (its seqinfo.ini), not 40 at 10.
    let dir_rate = video_frames(&video);
    assert_eq!(dir_rate.0, 20);
    // A failed run leaves no empty overlay folder.
    let failed = tmp("failed");
    let bad = tmp("bad.txt");
    std::fs::write(&bad, "1,1,10,10,20,40\n").unwrap();
    let (ok, _, _) = predict(
        &failed,
        &[
            "--frames",
            &frames(),
            "--tracks",
            s(&bad),
            "--max-tracks",
            "0",
        ],
    );
    assert!(!ok);
    assert!(!failed.join("overlay").exists() && !failed.exists());
}

#[test]
fn the_video_keeps_the_source_rate_and_windows_need_no_notice() {
    let v10 = tmp("ten.mp4");
    let (ok, _, err) = predict(
        &tmp("o"),
        &[
            "--frames",
            &frames(),
            "--tracks",
            &tracks(),
            "--video-out",
            s(&v10),
            "--no-overlay",
        ],
    );
    assert!(ok, "{err}");
    assert_eq!(video_frames(&v10), (40, "10/1".to_string()));
    // Windows are sampled at the model's rate from the 10 fps frames: no
    // rate is wrong, so none is said.
    assert!(
        !err.contains("notice: at") && !err.contains("rate is unknown"),
        "{err}"
    );
    // A 30 fps video: its rate, and no notice.
    let src = tmp("thirty.mp4");
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-framerate", "30", "-i"])
        .arg(fixture("vtest-excerpt/img1/%06d.jpg"))
        .args(["-frames:v", "20", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .arg(&*src)
        .status()
        .unwrap();
    assert!(st.success());
    let v30 = tmp("out30.mp4");
    let (ok, _, err) = predict(
        &tmp("o30"),
        &[
            "--video",
            s(&src),
            "--tracks",
            &tracks(),
            "--video-out",
            s(&v30),
            "--no-overlay",
        ],
    );
    assert!(ok, "{err}");
    assert_eq!(video_frames(&v30), (20, "30/1".to_string()));
    assert!(!err.contains("frame rate"), "{err}");
}

/// Ctrl-C, SIGTERM and SIGHUP stop a recording's run at the next frame:
/// every output is closed whole (the rows parse, the video plays every
/// frame drawn, run.json says what stopped it), and the exit code is the
/// shell's for the signal.
#[test]
fn a_signal_stops_a_recording_with_every_output_whole() {
    // 200 frames: the excerpt five times over, so the run is still going.
    let dir = tmp("long");
    std::fs::create_dir_all(&*dir).unwrap();
    for i in 0..200 {
        let src = fixture(&format!("vtest-excerpt/img1/{:06}.jpg", i % 40 + 1));
        std::fs::copy(src, dir.join(format!("{}.jpg", i + 1))).unwrap();
    }
    for (signal, code, name) in [
        ("INT", 130, "Ctrl-C"),
        ("TERM", 143, "SIGTERM"),
        ("HUP", 129, "SIGHUP"),
    ] {
        let (out, video) = (tmp(&format!("o{signal}")), tmp(&format!("v{signal}.mp4")));
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_vitped"))
            .args([
                "predict",
                "--backend",
                "cpu",
                "--frames",
                s(&dir),
                "--tracks",
                &tracks(),
            ])
            .args(["--out", s(&out), "--video-out", s(&video)])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let start = Instant::now();
        // Past frame 16, where the first windows are full: rows exist to keep.
        while overlays(&out) < 30 && start.elapsed() < Duration::from_secs(120) {
            std::thread::sleep(Duration::from_millis(50));
        }
        let partial = video.with_file_name(format!(".v{signal}.mp4.partial"));
        assert!(
            partial.exists(),
            "the video is written beside the target while it runs"
        );
        let kill = std::process::Command::new("kill")
            .args([&format!("-{signal}"), &child.id().to_string()])
            .status();
        assert!(kill.unwrap().success());
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{err}");
        assert!(err.contains(&format!("was stopped ({name})")), "{err}");
        let drawn = overlays(&out);
        assert!(drawn < 200, "the run ended early");
        assert!(!partial.exists(), "no hidden partial file is left");
        assert_eq!(
            video_frames(&video).0,
            drawn,
            "the video plays every frame drawn"
        );
        let rows = std::fs::read_to_string(out.join("predictions.csv")).unwrap();
        assert!(rows.lines().count() > 1 && rows.ends_with('\n'), "{rows}");
        assert!(
            rows.lines().skip(1).all(|l| l.split(',').count() == 3),
            "{rows}"
        );
        let run = std::fs::read_to_string(out.join("run.json")).unwrap();
        assert!(
            run.contains(&format!("\"stopped_by\": \"{name}\"")),
            "{run}"
        );
        assert!(out.join("summary.csv").exists());
    }
}

#[test]
fn the_time_reported_is_the_whole_run() {
    let start = Instant::now();
    let (ok, text, err) = predict(&tmp("timed"), &["--frames", &frames()]);
    let wall = start.elapsed().as_secs_f64();
    assert!(ok, "{err}");
    let line = text.lines().find(|l| l.contains("end to end")).unwrap();
    let secs: f64 = line
        .split(" in ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        secs > 0.6 * wall && secs <= wall,
        "{secs} s reported, {wall} s taken: {line}"
    );
    for stage in ["decode", "detect", "predict", "setup and files"] {
        assert!(line.contains(stage), "{line}");
    }
}

#[test]
fn the_batch_shrinks_to_fit_the_adapter() {
    // 32 tracks of 8 crops of 224x224 are 154 MB, over lavapipe's 128 MiB binding.
    let m = visual_model("spatiotemporal", 224, [8, 32, 32], 8);
    let out = tmp("big");
    let args = [
        "predict",
        "--backend",
        "gpu",
        "--frames",
        &frames(),
        "--tracks",
        &tracks(),
        "--weights",
        s(&m),
        "--out",
        s(&out),
        "--no-overlay",
    ];
    let (ok, _, err) = vitped(&args);
    assert!(ok, "{err}");
    assert!(
        err.contains("32 tracks per submission do not fit") && err.contains("--max-tracks 16"),
        "{err}"
    );
}

#[test]
fn json_rows_a_track_summary_and_the_notices_a_user_needs() {
    let out = tmp("json");
    let (ok, text, err) = predict(
        &out,
        &[
            "--frames",
            &frames(),
            "--tracks",
            &tracks(),
            "--format",
            "json",
        ],
    );
    assert!(ok, "{err}");
    assert!(err.contains("shipped pixel model"), "{err}");
    // It reads orientation: what the camera gave it is written beside.
    let context: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("context.json")).unwrap()).unwrap();
    assert!(context.iter().all(|c| c["orientation_from"].is_string()));
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("predictions.json")).unwrap()).unwrap();
    assert!(rows.len() > 40);
    for r in &rows {
        let p = r["probability"].as_f64().unwrap();
        assert_eq!(r["crossing"].as_bool().unwrap(), p >= 0.5, "{r}");
    }
    let summary: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    for t in &summary {
        let first = rows
            .iter()
            .find(|r| r["track"] == t["track"] && r["crossing"].as_bool().unwrap())
            .map(|r| r["frame"].clone());
        assert_eq!(
            t["first_crossing_frame"],
            first.unwrap_or(serde_json::Value::Null),
            "{t}"
        );
    }
    assert!(text.contains("summary.json"), "{text}");
    // Random weights, and a pose feature the estimator fills from the frames.
    let cfg = include_str!("../weights/configs/bbox-only.json")
        .replace(r#"["bbox"]"#, r#"["bbox", "pose"]"#);
    assert!(cfg.contains("pose"));
    let c = tmp("pose.json");
    std::fs::write(&c, cfg).unwrap();
    let m = tmp("pose.safetensors");
    assert!(vitped(&["init", "--config", s(&c), "--out", s(&m)]).0);
    let (ok, _, err) = predict(
        &tmp("pose"),
        &[
            "--frames",
            &frames(),
            "--tracks",
            &tracks(),
            "--weights",
            s(&m),
            "--no-overlay",
        ],
    );
    assert!(ok, "{err}");
    assert!(
        err.contains("untrained") && err.contains("vitped init"),
        "{err}"
    );
    assert!(
        err.contains("estimated") && err.contains("poses.csv"),
        "{err}"
    );
    assert!(!err.contains("zeros"), "{err}");
}

#[test]
fn frame_sources_know_their_length_and_rate() {
    use vitped::media::frames::FrameSource;
    let f = FrameSource::folder(&fixture("vtest-excerpt/img1")).unwrap();
    assert_eq!(
        (f.len_hint(), f.fps(), f.frame_size().unwrap()),
        (Some(40), Some(10.0), [768, 576])
    );
    let v = tmp("v.mp4");
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-framerate", "25", "-i"])
        .arg(fixture("vtest-excerpt/img1/%06d.jpg"))
        .args(["-frames:v", "12", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .arg(&*v)
        .status()
        .unwrap();
    assert!(st.success());
    let src = FrameSource::video(&v, false).unwrap();
    assert_eq!((src.len_hint(), src.fps()), (Some(12), Some(25.0)));
}

#[test]
fn inspect_reads_detectors_and_info_says_what_auto_runs() {
    let (ok, text, err) = vitped(&["inspect", "weights/nanodet-g-416.safetensors"]);
    assert!(ok, "{err}");
    assert!(
        text.contains("detector") && text.contains("stride 8") && text.contains("person"),
        "{text}"
    );
    let (_, text, _) = vitped(&["info"]);
    assert!(
        text.contains("--backend auto runs: the CPU backend"),
        "{text}"
    );
    let (_, text, _) = vitped(&["info", "--backend", "gpu"]);
    assert!(text.contains("--backend gpu runs: adapter [0]"), "{text}");
}

#[test]
fn temporary_folders_go_with_the_test() {
    let t = tmp("x");
    std::fs::write(&t, "x").unwrap();
    let dir = t.parent().unwrap().to_path_buf();
    drop(t);
    assert!(!dir.exists());
}

#[test]
fn a_gpu_that_fails_mid_stream_is_an_error_that_keeps_the_video_drawn() {
    let (out, video) = (tmp("o"), tmp("v.mp4"));
    let (ok, _, err) = common::vitped_env(
        &[
            "predict",
            "--weights",
            BOX_MODEL,
            "--backend",
            "gpu",
            "--frames",
            &frames(),
            "--tracks",
            &tracks(),
            "--out",
            s(&out),
            "--video-out",
            s(&video),
        ],
        &[("VITPED_GPU_TIMEOUT_S", "0.000001")],
    );
    assert!(!ok, "{err}");
    assert!(err.contains("gpu:"), "{err}");
    assert!(!video.with_file_name(".v.mp4.partial").exists());
    // The frames before the first full window (frame 6: 15/30 s at the
    // excerpt's 10 fps) were drawn, and stay, in the overlays and the video.
    let drawn = overlays(&out);
    assert!(drawn >= 5, "{drawn}");
    assert_eq!(video_frames(&video).0, drawn, "{err}");
}

/// The overlays are written on a thread of their own: an encoder that stops
/// (here ffmpeg refusing a container it does not know) still ends the run
/// with its error, and no video, partial or whole, is left.
#[test]
fn an_encoder_that_stops_ends_the_run_with_its_error() {
    let (out, video) = (tmp("enc"), tmp("v.notacontainer"));
    let (ok, _, err) = predict(
        &out,
        &[
            "--frames",
            &frames(),
            "--tracks",
            &tracks(),
            "--video-out",
            s(&video),
        ],
    );
    assert!(!ok, "{err}");
    assert!(
        err.contains("ffmpeg stopped taking frames") || err.contains("could not encode"),
        "{err}"
    );
    let partial = video.with_file_name(".v.notacontainer.partial");
    assert!(!video.exists() && !partial.exists());
}

/// `OUT/run.json` says what the run read and did, with each frame's
/// latency as percentiles, and the last line gives them too.
#[test]
fn run_json_holds_the_frames_and_the_latency() {
    let out = tmp("run-json");
    let (ok, stdout, err) = predict(&out, &["--frames", &frames(), "--tracks", &tracks()]);
    assert!(ok, "{err}");
    assert!(stdout.contains("latency p50 "), "{stdout}");
    let text = std::fs::read_to_string(out.join("run.json")).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(j["frames_read"], 40, "{text}");
    assert_eq!(j["frames_processed"], 40, "{text}");
    assert_eq!(j["frames_dropped"], 0, "{text}");
    assert_eq!(
        j["predictions"].as_u64(),
        Some(rows(&out).len() as u64),
        "{text}"
    );
    let l = &j["latency_ms"];
    let q: Vec<f64> = ["p50", "p95", "p99", "max"]
        .iter()
        .map(|k| l[k].as_f64().unwrap())
        .collect();
    assert!(q[0] > 0.0 && q.windows(2).all(|w| w[0] <= w[1]), "{text}");
    assert!(j["stage_seconds"]["predict"].as_f64().is_some(), "{text}");
}
