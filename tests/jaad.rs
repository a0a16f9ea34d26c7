//! The benchmark's sequences reproduced from the JAAD annotations that
//! `VITPED_JAAD` names (default ../shared/jaad). Without the folder these tests
//! fail loudly with how to get it: they never pass silently.

use std::path::{Path, PathBuf};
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
    let scratch = common::tmp("jaad");
    let dir = scratch.to_path_buf();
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

/// The features the context check compares: 8 traffic then 10 appearance values.
const CONTEXT: [Feature; 7] = [
    Feature::PedCrossing,
    Feature::PedSign,
    Feature::StopSign,
    Feature::TrafficLight,
    Feature::RoadType,
    Feature::Orientation,
    Feature::Carrying,
];

/// A video's traffic and appearance XML, read whole from `dir`.
fn context_files(dir: &Path, video: &str) -> (String, String) {
    let read = |sub: &str, tail: &str| {
        std::fs::read_to_string(dir.join(sub).join(format!("{video}_{tail}.xml"))).unwrap()
    };
    (
        read("annotations_traffic", "traffic"),
        read("annotations_appearance", "appearance"),
    )
}

/// The 8 traffic values of `frame` (crossing, signs, light, road type) from
/// a parse of the traffic file of its own.
fn traffic_context(traffic: &str, frame: &str) -> Vec<f32> {
    let t = roxmltree::Document::parse(traffic).unwrap();
    let f = t
        .descendants()
        .find(|n| n.has_tag_name("frame") && n.attribute("id") == Some(frame))
        .unwrap();
    let road = t
        .descendants()
        .find(|n| n.has_tag_name("road_type"))
        .unwrap()
        .text()
        .unwrap();
    let bit = |name: &str| {
        if f.attribute(name) == Some("1") {
            1.0
        } else {
            0.0
        }
    };
    let light = f.attribute("traffic_light").unwrap();
    vec![
        bit("ped_crossing"),
        bit("ped_sign"),
        bit("stop_sign"),
        f32::from(u8::from(light == "red")),
        f32::from(u8::from(light == "green")),
        f32::from(u8::from(road == "street")),
        f32::from(u8::from(road == "parking_lot")),
        f32::from(u8::from(road == "garage")),
    ]
}

/// The 10 appearance values (orientation, then what is carried) of
/// `pedestrian` at `frame` from a parse of the appearance file of its own;
/// all 0 where the file has no box for that frame.
fn appearance_context(appearance: &str, pedestrian: &str, frame: &str) -> Vec<f32> {
    let a = roxmltree::Document::parse(appearance).unwrap();
    let b = a
        .descendants()
        .filter(|n| n.has_tag_name("track") && n.attribute("id") == Some(pedestrian))
        .flat_map(|t| t.children())
        .find(|n| n.has_tag_name("box") && n.attribute("frame") == Some(frame));
    [
        "pose_front",
        "pose_back",
        "pose_left",
        "pose_right",
        "phone",
        "umbrella",
        "stroller_cart",
        "bicycle_motorcycle",
        "baby",
        "object",
    ]
    .into_iter()
    .map(|name| b.map_or(0.0, |b| f32::from(u8::from(b.attribute(name) == Some("1")))))
    .collect()
}

/// The context features of a window's first frame, read back from the XML by
/// a parse of its own (roxmltree over the raw files, not the engine's reader).
#[test]
fn context_features_follow_the_traffic_and_appearance_files() {
    use std::collections::HashMap;
    use vitped::data::sequences::windows_with;
    let dir = jaad();
    let ws = windows_with(&dir, Subset::All, Split::Val, true).unwrap();
    let plain = windows(&dir, Subset::All, Split::Val).unwrap();
    assert_eq!(ws.len(), plain.len(), "context changes no window");
    assert!(ws.iter().all(|w| w.has_context()));
    let mut files: HashMap<String, (String, String)> = HashMap::new();
    let (mut crossings, mut oriented, mut checked) = (0, 0, 0);
    for w in ws.iter().step_by(7) {
        let (traffic, appearance) = files
            .entry(w.video.clone())
            .or_insert_with(|| context_files(&dir, &w.video));
        let frame = w.start_frame.to_string();
        let mut want = traffic_context(traffic, &frame);
        want.extend(appearance_context(appearance, &w.pedestrian, &frame));
        let got = features(w, &CONTEXT, false, SpeedEncoding::Code);
        assert_eq!(got.len(), 16 * 18);
        assert_eq!(
            &got[..18],
            &want[..],
            "{} {} frame {frame}",
            w.video,
            w.pedestrian
        );
        crossings += usize::from(want[0] == 1.0);
        oriented += usize::from(want[8..12].iter().sum::<f32>() > 0.0);
        checked += 1;
    }
    // The check must have seen both values of the flags it compares.
    assert!(
        checked > 100 && crossings > 10 && crossings < checked,
        "{crossings}/{checked}"
    );
    assert!(oriented > 10 && oriented < checked, "{oriented}/{checked}");
}

#[test]
fn context_features_need_their_folders() {
    let tmp = common::tmp("jaad-no-traffic");
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/jaad-excerpt");
    for sub in [
        "annotations",
        "annotations_vehicle",
        "annotations_attributes",
        "split_ids/default",
    ] {
        std::fs::create_dir_all(tmp.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), tmp.join(sub).join(e.file_name())).unwrap();
        }
    }
    let e = vitped::data::sequences::windows_with(&tmp, Subset::All, Split::Test, true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("annotations_traffic"), "{e}");
    // Without context the folder still reads.
    assert!(!windows(&tmp, Subset::All, Split::Test).unwrap().is_empty());
    // A window without its records cannot make a context feature.
    let spec = vitped::data::features::FeatureSpec {
        stream: "nonvisual".into(),
        features: vec![Feature::Bbox, Feature::Orientation],
        normalize: true,
        speed: SpeedEncoding::Code,
    };
    let ws = windows(&tmp, Subset::All, Split::Test).unwrap();
    let e = spec.stack(&ws).unwrap_err().to_string();
    assert!(
        e.contains("orientation") && e.contains("carries no such records"),
        "{e}"
    );
}

/// A config reading context features: `dataset` writes them from the
/// excerpt's files, `predict` (frames and tracks, no annotations) refuses it.
#[test]
fn dataset_writes_context_features_and_predict_refuses_them() {
    use common::{fails_with, s, tmp, vitped};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = tmp("context.json");
    std::fs::write(
        &config,
        r#"{"format": "vitped-1", "streams": [{"kind": "nonvisual", "name": "nonvisual",
            "features": ["bbox", "ped_crossing", "traffic_light", "orientation"],
            "d_model": 8, "heads": 2, "layers": 1, "mlp_dim": 8}], "fusion": {"kind": "gap"}}"#,
    )
    .unwrap();
    let out = tmp("context-set.safetensors");
    let excerpt = root.join("tests/fixtures/jaad-excerpt");
    let (ok, _, err) = vitped(&[
        "dataset",
        "--jaad",
        s(&excerpt),
        "--subset",
        "all",
        "--split",
        "test",
        "--config",
        s(&config),
        "--out",
        s(&out),
    ]);
    assert!(ok, "{err}");
    let bytes = std::fs::read(&out).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor("nonvisual").unwrap();
    assert_eq!(&t.shape()[1..], &[15, 4 + 1 + 2 + 4]);
    let v: Vec<f32> = t
        .data()
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let oriented = v
        .chunks(11)
        .filter(|r| r[7..11].iter().sum::<f32>() == 1.0)
        .count();
    assert!(
        oriented > v.len() / 11 / 2,
        "{oriented} of {} steps have one orientation",
        v.len() / 11
    );

    let model = tmp("context.safetensors");
    let (ok, _, err) = vitped(&["init", "--config", s(&config), "--out", s(&model)]);
    assert!(ok, "{err}");
    fails_with(
        &[
            "predict",
            "--frames",
            s(&root.join("tests/fixtures/vtest-excerpt/img1")),
            "--tracks",
            s(&root.join("tests/fixtures/vtest-excerpt/tracks.txt")),
            "--weights",
            s(&model),
            "--out",
            s(&tmp("context-predict")),
        ],
        &["ped_crossing", "JAAD windows"],
    );
}
