//! The benchmark's sequences reproduced from the JAAD annotations that
//! `VITPED_JAAD` names (default ../shared/jaad). Without the folder these tests
//! fail loudly with how to get it: they never pass silently.

use std::path::PathBuf;
use std::time::Instant;

use vitped::config::{Feature, SpeedEncoding};
use vitped::data::sequences::{features, windows, Split, Subset};

mod common;

fn jaad() -> PathBuf {
    common::jaad_dir()
}

fn count(subset: Subset, split: Split) -> (usize, usize) {
    let w = windows(&jaad(), subset, split).unwrap();
    (w.len(), w.iter().filter(|w| w.label == 1).count())
}

#[test]
fn sequence_counts_match_jaad_md() {
    let t = Instant::now();
    assert_eq!(
        count(Subset::All, Split::Train),
        (8613, 1760),
        "jaad_all train"
    );
    assert_eq!(
        count(Subset::All, Split::Test),
        (6732, 1177),
        "jaad_all test"
    );
    assert_eq!(
        count(Subset::Beh, Split::Train),
        (2134, 1760),
        "jaad_beh train"
    );
    assert_eq!(
        count(Subset::Beh, Split::Test),
        (1881, 1177),
        "jaad_beh test"
    );
    eprintln!(
        "read both splits twice in {:.2} s",
        t.elapsed().as_secs_f64()
    );
}

#[test]
fn delta_features_start_from_the_first_box() {
    let w = &windows(&jaad(), Subset::Beh, Split::Test).unwrap()[0];
    let f = features(
        w,
        &[Feature::Bbox, Feature::Center, Feature::Speed],
        true,
        SpeedEncoding::Onehot,
    );
    assert_eq!(f.len(), 15 * (4 + 2 + 5));
    let delta: Vec<f32> = (0..4).map(|k| w.boxes[1][k] - w.boxes[0][k]).collect();
    assert_eq!(&f[..4], &delta[..]);
    let one_hot = &f[6..11];
    assert_eq!(one_hot.iter().sum::<f32>(), 1.0);
    assert_eq!(one_hot[w.actions[1] as usize], 1.0);
    let raw = features(w, &[Feature::Bbox], false, SpeedEncoding::Code);
    assert_eq!(raw.len(), 16 * 4);
    assert_eq!(&raw[..4], &w.boxes[0]);
}

#[test]
fn malformed_xml_names_the_file() {
    let dir = std::env::temp_dir().join(format!("vitped-jaad-{}", std::process::id()));
    for sub in [
        "annotations",
        "annotations_vehicle",
        "annotations_attributes",
    ] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    std::fs::write(
        dir.join("annotations/video_0001.xml"),
        "<annotations><meta><task><size>10</size></task></meta><track label=\"ped\">",
    )
    .unwrap();
    let e = vitped::data::jaad::read_video(&dir, "video_0001")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("video_0001.xml") && e.contains("malformed XML"),
        "{e}"
    );
    let e = vitped::data::jaad::read_video(&dir, "video_0002")
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("video_0002.xml"), "{e}");
}
