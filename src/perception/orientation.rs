//! Body orientation from keypoints and motion: which way a pedestrian faces,
//! as JAAD's four appearance flags (`pose_front`, `pose_back`, `pose_left`,
//! `pose_right`, seen from the camera). The rule and how its thresholds were
//! chosen are in `docs/POSE.md` ("Orientation").

use std::collections::{BTreeMap, VecDeque};

use super::pose::{Pose, MIN_SCORE};
use super::tracks::Detection;

/// Which way a pedestrian faces, seen from the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Orientation {
    /// Towards the camera.
    Front,
    /// Away from it.
    Back,
    /// Towards the image's left.
    Left,
    /// Towards the image's right.
    Right,
}

impl Orientation {
    /// The bit of `data::context::APPEARANCE` this orientation sets.
    pub fn appearance_bit(self) -> usize {
        match self {
            Orientation::Front => 0,
            Orientation::Back => 1,
            Orientation::Left => 2,
            Orientation::Right => 3,
        }
    }

    /// JAAD's name of the flag.
    pub fn name(self) -> &'static str {
        ["pose_front", "pose_back", "pose_left", "pose_right"][self.appearance_bit()]
    }

    /// The word written in outputs and drawn on overlays: front, back,
    /// left or right.
    pub fn word(self) -> &'static str {
        &self.name()[5..]
    }
}

/// Shoulders (or hips) at least this far apart, in box heights, face the
/// camera or away from it, unless the head says profile; closer, the body
/// is side-on. An adult's shoulders span about 0.23 of their height, so
/// this is a turn of about 70°.
pub const FRONTAL_WIDTH: f32 = 0.08;
/// The nose this far, in box heights, ahead of the ears' midpoint is a
/// head in profile: it overrules wide shoulders, which MoveNet often
/// spreads on a side-on walker seen from above.
pub const PROFILE_NOSE: f32 = 0.0775;
/// The nose off the shoulders' midpoint by at least this share of the
/// shoulders' width is a body turned side-on.
pub const TURNED_NOSE: f32 = 0.6;
/// The nose this far, in box heights, to one side of the shoulders'
/// midpoint says which way a side-on head faces.
pub const NOSE_OFFSET: f32 = 0.02;
/// Box-centre motion of at least this, in box heights per frame, says which
/// way a side-on pedestrian whose face is not seen is walking.
pub const MIN_MOTION: f32 = 0.01;
/// Frames of motion averaged.
pub const MOTION_FRAMES: usize = 8;

const NOSE: usize = 0;
const EARS: [usize; 2] = [3, 4];
const SHOULDERS: [usize; 2] = [5, 6];
const HIPS: [usize; 2] = [11, 12];

/// What told a pedestrian's orientation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cue {
    /// The keypoints (shoulders, hips, nose, ears).
    Keypoints,
    /// The track's motion: the keypoints did not say.
    Motion,
}

impl Cue {
    /// The name written in `context.csv`'s `orientation_from`.
    pub fn name(self) -> &'static str {
        match self {
            Cue::Keypoints => "keypoints",
            Cue::Motion => "motion",
        }
    }
}

/// A pedestrian's orientation and the cue that told it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Facing {
    /// Which way they face.
    pub orientation: Orientation,
    /// What said so.
    pub from: Cue,
}

/// The orientation of one pedestrian: `pose` in frame pixels, `height` the
/// box's height in pixels, `motion` the box centre's horizontal motion in
/// box heights per frame. `None` where neither keypoints nor motion say.
pub fn orientation(pose: &Pose, height: f32, motion: f32) -> Option<Orientation> {
    facing(pose, height, motion).map(|f| f.orientation)
}

/// [`orientation`] with the cue that told it. The rule and how its
/// thresholds were fitted are in docs/POSE.md ("Orientation, measured").
pub fn facing(pose: &Pose, height: f32, motion: f32) -> Option<Facing> {
    let keypoints = |orientation| Facing {
        orientation,
        from: Cue::Keypoints,
    };
    let h = height.max(1.0);
    let seen = |k: usize| pose[k].score >= MIN_SCORE;
    let pair = |[l, r]: [usize; 2]| (seen(l) && seen(r)).then(|| (pose[l].x, pose[r].x));
    let torso = pair(SHOULDERS).or_else(|| pair(HIPS));
    let nose = seen(NOSE).then_some(pose[NOSE].x);
    let head = pair(EARS)
        .zip(nose)
        .map(|((l, r), n)| (n - (l + r) / 2.0) / h);
    let profile = head.filter(|v| v.abs() >= PROFILE_NOSE);
    // Facing the camera, the left shoulder is on the image's right.
    let frontal = |l: f32, r: f32| {
        if l > r {
            Orientation::Front
        } else {
            Orientation::Back
        }
    };
    let off = torso.zip(nose).map(|((l, r), n)| (n - (l + r) / 2.0) / h);
    if let Some((l, r)) = torso {
        let width = (l - r) / h;
        let turned = off.is_some_and(|o| o.abs() >= TURNED_NOSE * width.abs());
        if width.abs() >= FRONTAL_WIDTH && profile.is_none() && !turned {
            return Some(keypoints(frontal(l, r)));
        }
    }
    if let Some(p) = profile.or(off.filter(|o| o.abs() >= NOSE_OFFSET)) {
        return Some(keypoints(side(p)));
    }
    if motion.abs() >= MIN_MOTION {
        return Some(Facing {
            orientation: side(motion),
            from: Cue::Motion,
        });
    }
    // Narrow shoulders, a head that says nothing, standing: the
    // shoulders' order still tells front from back.
    torso.map(|(l, r)| keypoints(frontal(l, r)))
}

fn side(dx: f32) -> Orientation {
    if dx < 0.0 {
        Orientation::Left
    } else {
        Orientation::Right
    }
}

/// Each track's recent box centres, for the motion cue.
#[derive(Default)]
pub struct Motion {
    centres: BTreeMap<String, VecDeque<f64>>,
}

impl Motion {
    /// Adds this frame's boxes; the motion of each, in box heights per frame
    /// (0 for a track's first frame). Tracks not in `tracks` are forgotten.
    pub fn update(&mut self, tracks: &[Detection]) -> Vec<f32> {
        self.centres
            .retain(|id, _| tracks.iter().any(|d| &d.track == id));
        tracks
            .iter()
            .map(|d| {
                let q = self.centres.entry(d.track.clone()).or_default();
                q.push_back((d.bbox[0] + d.bbox[2]) / 2.0);
                if q.len() > MOTION_FRAMES {
                    q.pop_front();
                }
                let h = (d.bbox[3] - d.bbox[1]).max(1.0);
                let (first, last) = (q[0], q[q.len() - 1]);
                ((last - first) / (q.len().max(2) - 1) as f64 / h) as f32
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::super::pose::Keypoint;
    use super::*;

    /// A pose with only the listed keypoints seen, at (x, 50).
    fn pose(points: &[(usize, f32)]) -> Pose {
        let mut p = [Keypoint {
            x: 0.0,
            y: 0.0,
            score: 0.0,
        }; 17];
        for &(k, x) in points {
            p[k] = Keypoint {
                x,
                y: 50.0,
                score: 0.9,
            };
        }
        p
    }

    #[test]
    fn wide_shoulders_face_front_when_the_left_one_is_on_the_right() {
        // 30 px apart on a 100 px box: 0.3 box heights.
        let front = pose(&[(5, 65.0), (6, 35.0), (0, 50.0)]);
        assert_eq!(orientation(&front, 100.0, 0.0), Some(Orientation::Front));
        let back = pose(&[(5, 35.0), (6, 65.0), (0, 50.0)]);
        assert_eq!(orientation(&back, 100.0, 0.5), Some(Orientation::Back));
        // 9 px is wide enough, 7 px is side-on: motion decides.
        let just = pose(&[(5, 45.5), (6, 54.5)]);
        assert_eq!(orientation(&just, 100.0, 0.3), Some(Orientation::Back));
        let side = pose(&[(5, 46.5), (6, 53.5)]);
        assert_eq!(orientation(&side, 100.0, 0.3), Some(Orientation::Right));
        // ...and standing still, the shoulders' order.
        assert_eq!(orientation(&side, 100.0, 0.0), Some(Orientation::Back));
        // Hips stand in for unseen shoulders.
        let hips = pose(&[(11, 62.0), (12, 38.0), (0, 50.0)]);
        assert_eq!(orientation(&hips, 100.0, 0.0), Some(Orientation::Front));
    }

    #[test]
    fn a_head_in_profile_overrules_wide_shoulders() {
        // Shoulders 20 px apart in back order, ears at 50, the nose 8 px
        // ahead of them: a walker side-on to the left.
        let seen_from_above = pose(&[(5, 40.0), (6, 60.0), (3, 49.0), (4, 51.0), (0, 42.0)]);
        let f = facing(&seen_from_above, 100.0, 0.0).unwrap();
        assert_eq!((f.orientation, f.from), (Orientation::Left, Cue::Keypoints));
        // 7 px ahead is not profile: the back stands.
        let turned_head = pose(&[(5, 40.0), (6, 60.0), (3, 49.0), (4, 51.0), (0, 57.0)]);
        assert_eq!(
            orientation(&turned_head, 100.0, 0.0),
            Some(Orientation::Back)
        );
        // The nose off the shoulders' midpoint by 0.6 of their width:
        // turned side-on, whatever the ears.
        let turned = pose(&[(5, 60.0), (6, 40.0), (0, 63.0)]);
        assert_eq!(orientation(&turned, 100.0, -0.5), Some(Orientation::Right));
    }

    #[test]
    fn side_on_bodies_face_where_the_nose_points_else_where_they_walk() {
        let left = pose(&[(5, 52.0), (6, 48.0), (0, 44.0)]);
        assert_eq!(orientation(&left, 100.0, 0.3), Some(Orientation::Left));
        let right = pose(&[(5, 52.0), (6, 48.0), (0, 56.0)]);
        assert_eq!(orientation(&right, 100.0, -0.3), Some(Orientation::Right));
        // The nose over the midpoint says nothing: motion decides.
        let level = pose(&[(5, 52.0), (6, 48.0), (0, 50.5)]);
        let f = facing(&level, 100.0, -0.02).unwrap();
        assert_eq!((f.orientation, f.from), (Orientation::Left, Cue::Motion));
        assert_eq!(orientation(&level, 100.0, 0.02), Some(Orientation::Right));
        // Nothing seen: motion alone, or nothing.
        assert_eq!(
            orientation(&pose(&[]), 100.0, 0.05),
            Some(Orientation::Right)
        );
        assert_eq!(orientation(&pose(&[]), 100.0, 0.0), None);
    }

    #[test]
    fn motion_is_the_mean_centre_step_in_box_heights_and_forgets_lost_tracks() {
        let det = |track: &str, x: f64| Detection {
            track: track.into(),
            bbox: [x, 0.0, x + 20.0, 100.0],
            score: 1.0,
        };
        let mut m = Motion::default();
        assert_eq!(m.update(&[det("a", 0.0)]), vec![0.0]);
        assert_eq!(m.update(&[det("a", 2.0)]), vec![0.02]);
        let v = m.update(&[det("a", 6.0), det("b", 0.0)]);
        assert!((v[0] - 0.03).abs() < 1e-6 && v[1] == 0.0, "{v:?}");
        m.update(&[det("b", 1.0)]);
        assert_eq!(m.update(&[det("a", 50.0)]), vec![0.0]);
        for k in 0..20 {
            m.update(&[det("a", 50.0 + 10.0 * f64::from(k))]);
        }
        // Only the last MOTION_FRAMES centres count.
        assert!((m.update(&[det("a", 250.0)])[0] - 0.1).abs() < 1e-6);
    }
}
