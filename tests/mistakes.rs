//! Mistakes a new user makes that once gave a silent wrong answer: each is
//! now an error (or a notice that changes what is written) naming the
//! cause.

mod common;

use std::path::Path;

use common::{fails_with, s, tmp, vitped};

const FRAMES: &str = "tests/fixtures/vtest-excerpt/img1";
const TRACKS: &str = "tests/fixtures/vtest-excerpt/tracks.txt";

/// `predict` on the excerpt's frames and tracks into `out`, then `extra`.
fn on_excerpt<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "predict", "--frames", FRAMES, "--tracks", TRACKS, "--out", out,
    ];
    args.extend(extra);
    args
}

fn excerpt_video(dir: &Path) -> std::path::PathBuf {
    let v = dir.join("in.mp4");
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "10", "-i"])
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(FRAMES)
                .join("%06d.jpg"),
        )
        .args(["-frames:v", "20", "-pix_fmt", "yuv420p"])
        .arg(&v)
        .status()
        .unwrap();
    assert!(st.success());
    v
}

#[test]
fn an_output_that_is_an_input_is_refused_and_the_input_left_alone() {
    let dir = tmp("inputs");
    std::fs::create_dir_all(&*dir).unwrap();
    let video = excerpt_video(&dir);
    let before = std::fs::read(&video).unwrap();
    let out = dir.join("out");
    fails_with(
        &[
            "predict",
            "--video",
            s(&video),
            "--tracks",
            TRACKS,
            "--out",
            s(&out),
            "--video-out",
            s(&video),
        ],
        &["is both --video and --video-out"],
    );
    assert_eq!(
        std::fs::read(&video).unwrap(),
        before,
        "the input is untouched"
    );
    // The tracks inside OUT, which --overwrite would replace.
    let tracks = dir.join("tracks.txt");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join(TRACKS), &tracks).unwrap();
    fails_with(
        &[
            "predict",
            "--frames",
            FRAMES,
            "--tracks",
            s(&tracks),
            "--out",
            s(&dir),
            "--overwrite",
        ],
        &["is both --tracks and --out's tracks.txt"],
    );
    assert!(tracks.exists());
    fails_with(
        &on_excerpt(s(&out), &["--save-inputs", TRACKS]),
        &["is both --tracks and --save-inputs"],
    );
}

#[test]
fn a_csv_header_that_misnames_its_box_columns_is_an_error_naming_the_cause() {
    // x1,y1,x2,y2 data under a left,top,width,height header: the boxes
    // read twice as far right and down as they are.
    let mot = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(TRACKS)).unwrap();
    let mut csv = String::from("frame,track,left,top,width,height\n");
    for l in mot.lines() {
        let f: Vec<f64> = l.split(',').take(6).map(|v| v.parse().unwrap()).collect();
        csv += &format!(
            "{},{},{},{},{},{}\n",
            f[0],
            f[1],
            f[2],
            f[3],
            f[2] + f[4],
            f[3] + f[5]
        );
    }
    let p = tmp("tracks.csv");
    std::fs::write(&*p, csv).unwrap();
    let out = tmp("out");
    fails_with(
        &[
            "predict",
            "--frames",
            FRAMES,
            "--tracks",
            s(&p),
            "--out",
            s(&out),
        ],
        &[
            "reach past the frame's edge",
            "header names the columns wrongly",
        ],
    );
    assert!(!out.exists(), "nothing is left of a refused run");
}

#[test]
fn an_ego_action_for_a_model_that_reads_no_speed_is_refused() {
    let out = tmp("out");
    let fast = ["--ego-action", "moving-fast"];
    fails_with(
        &on_excerpt(s(&out), &fast),
        &["--ego-action", "reads no `speed` feature"],
    );
    let nonvisual = ["--weights", "weights/nonvisual-jaad_beh.safetensors"];
    let (ok, _, err) = vitped(&on_excerpt(
        s(&out),
        &[&nonvisual[..], &fast, &["--no-overlay"]].concat(),
    ));
    assert!(ok, "{err}");
    assert!(
        err.contains("every frame gets --ego-action MovingFast"),
        "{err}"
    );
}

/// summary.csv says when each track was first seen and when first
/// predicted on: a window fills after the first sighting, so they differ.
#[test]
fn the_summary_tells_first_seen_from_first_predicted() {
    let out = tmp("out");
    let (ok, _, err) = vitped(&on_excerpt(s(&out), &["--no-overlay"]));
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("track,first_seen_frame,last_seen_frame,first_predicted_frame,last_predicted_frame,predictions,max_probability,first_crossing_frame")
    );
    let mot = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(TRACKS)).unwrap();
    let mut checked = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let seen: usize = f[1].parse().unwrap();
        let first_in_file = mot
            .lines()
            .filter(|m| m.split(',').nth(1) == Some(f[0]))
            .map(|m| m.split(',').next().unwrap().parse::<usize>().unwrap())
            .min()
            .unwrap();
        assert_eq!(seen, first_in_file, "{l}");
        if let Ok(predicted) = f[3].parse::<usize>() {
            assert!(
                predicted > seen,
                "a window fills after the first sighting: {l}"
            );
            checked += 1;
        } else {
            assert_eq!(f[5], "0", "{l}");
        }
    }
    assert!(checked > 0, "{text}");
}
