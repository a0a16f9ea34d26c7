//! SORT (Bewley et al., "Simple Online and Realtime Tracking", 2016): each
//! track's box is predicted by a constant-velocity Kalman filter, detections
//! are matched to the predictions by the Hungarian method on IoU, a match
//! below `iou` is refused, unmatched detections start tracks, and a track
//! unseen for more than `max_age` frames ends. A track is reported from its
//! `min_hits`-th consecutive match on (and from the first frames of the
//! sequence, as SORT does).
//!
//! Two choices differ from the paper's code. Once confirmed (`min_hits`
//! matches in a row), a track is reported at every frame it is matched,
//! also right after a missed detection (DeepSORT's tentative/confirmed
//! states; SORT waits for `min_hits` matches again, which on TUD with 10 %
//! of the boxes dropped costs a fifth of the recall). And the filter runs per box
//! coordinate (centre x, centre y, width, height, each with its velocity)
//! with noise proportional to the box height, instead of one 7-state filter
//! over centre, area and aspect ratio. It keeps the filter 2×2 and readable;
//! both predict a box moving at constant speed.

use super::assignment::assign;

/// How the tracker associates and when tracks start and end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerOptions {
    /// Frames a track may go unmatched before it ends.
    pub max_age: usize,
    /// Consecutive matches before a track is reported.
    pub min_hits: usize,
    /// Least IoU of a match.
    pub iou: f64,
    /// Detections scoring below this are ignored.
    pub min_score: f64,
}

impl Default for TrackerOptions {
    /// SORT's published settings (`max_age` 1, `min_hits` 3, IoU 0.3), with
    /// `max_age` 3: one missed detection should not end a pedestrian's track,
    /// whose windows need 16 frames.
    fn default() -> Self {
        TrackerOptions {
            max_age: 3,
            min_hits: 3,
            iou: 0.3,
            min_score: 0.0,
        }
    }
}

/// One reported box: `[x1, y1, x2, y2]` pixels, the track id (1-based), and
/// the score of the detection it was matched to.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackedBox {
    /// The track's id, 1-based, never reused.
    pub id: u64,
    /// The filtered box.
    pub bbox: [f64; 4],
    /// The matched detection's score.
    pub score: f64,
}

/// Position and velocity of one coordinate, with their covariance.
#[derive(Clone, Copy, Debug)]
struct Axis {
    x: f64,
    v: f64,
    p: [[f64; 2]; 2],
}

impl Axis {
    fn new(z: f64, r: f64) -> Self {
        // The velocity is unknown at first: a wide prior, as SORT's.
        Axis {
            x: z,
            v: 0.0,
            p: [[r, 0.0], [0.0, 100.0 * r]],
        }
    }

    /// x += v; P = F P Fᵀ + Q with a white-noise acceleration of variance q.
    fn predict(&mut self, q: f64) {
        self.x += self.v;
        let [[a, b], [c, d]] = self.p;
        self.p = [
            [a + b + c + d + q / 4.0, b + d + q / 2.0],
            [c + d + q / 2.0, d + q],
        ];
    }

    /// The Kalman update with a measurement z of variance r.
    fn update(&mut self, z: f64, r: f64) {
        let [[a, b], [c, d]] = self.p;
        let s = a + r;
        let (k0, k1) = (a / s, c / s);
        let y = z - self.x;
        self.x += k0 * y;
        self.v += k1 * y;
        self.p = [[(1.0 - k0) * a, (1.0 - k0) * b], [c - k1 * a, d - k1 * b]];
    }
}

/// Measurement and process noise, as fractions of the box height.
const MEASURE_STD: f64 = 0.05;
const PROCESS_STD: f64 = 0.02;

/// The variance of a measured coordinate of a box of height `h`.
fn measure_var(h: f64) -> f64 {
    (MEASURE_STD * h).powi(2).max(1e-6)
}

#[derive(Clone, Debug)]
struct Track {
    id: u64,
    /// Centre x, centre y, width, height.
    axes: [Axis; 4],
    since_update: usize,
    streak: usize,
    confirmed: bool,
    score: f64,
}

impl Track {
    fn new(id: u64, b: &[f64; 4], score: f64) -> Self {
        let z = measure(b);
        let r = measure_var(z[3]);
        Track {
            id,
            axes: z.map(|v| Axis::new(v, r)),
            since_update: 0,
            streak: 1,
            confirmed: false,
            score,
        }
    }

    fn height(&self) -> f64 {
        self.axes[3].x.max(1.0)
    }

    fn bbox(&self) -> [f64; 4] {
        let [cx, cy, w, h] = self.axes.map(|a| a.x);
        let (w, h) = (w.max(0.0), h.max(0.0));
        [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0]
    }
}

fn measure(b: &[f64; 4]) -> [f64; 4] {
    [
        (b[0] + b[2]) / 2.0,
        (b[1] + b[3]) / 2.0,
        b[2] - b[0],
        b[3] - b[1],
    ]
}

/// Intersection over union of two `[x1, y1, x2, y2]` boxes (0 when either is empty).
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

impl TrackedBox {
    /// As a track-file record, the tracker's id as the track's name.
    pub fn detection(self) -> super::tracks::Detection {
        super::tracks::Detection {
            track: self.id.to_string(),
            bbox: self.bbox,
            score: self.score,
        }
    }
}

/// The tracker's state across frames.
#[derive(Clone, Debug)]
pub struct Tracker {
    opts: TrackerOptions,
    tracks: Vec<Track>,
    next_id: u64,
    frame: usize,
}

impl Tracker {
    /// A tracker with no tracks.
    pub fn new(opts: TrackerOptions) -> Self {
        Tracker {
            opts,
            tracks: Vec::new(),
            next_id: 1,
            frame: 0,
        }
    }

    /// The options it was made with.
    pub fn options(&self) -> TrackerOptions {
        self.opts
    }

    /// Tracks alive: confirmed, tentative and coasting ones.
    pub fn alive(&self) -> usize {
        self.tracks.len()
    }

    /// Takes one frame's detections (`[x1, y1, x2, y2]`, score) and returns
    /// the tracks reported at that frame.
    pub fn update(&mut self, detections: &[([f64; 4], f64)]) -> Vec<TrackedBox> {
        self.frame += 1;
        let dets: Vec<&([f64; 4], f64)> = detections
            .iter()
            .filter(|(b, s)| *s >= self.opts.min_score && b[2] > b[0] && b[3] > b[1])
            .collect();
        for t in &mut self.tracks {
            let q = (PROCESS_STD * t.height()).powi(2);
            t.axes.iter_mut().for_each(|a| a.predict(q));
            t.since_update += 1;
        }
        let (nt, nd) = (self.tracks.len(), dets.len());
        let predicted: Vec<[f64; 4]> = self.tracks.iter().map(Track::bbox).collect();
        let cost: Vec<f64> = predicted
            .iter()
            .flat_map(|p| dets.iter().map(move |(b, _)| -iou(p, b)))
            .collect();
        let mut det_taken = vec![false; nd];
        for (ti, di) in assign(&cost, nt, nd).into_iter().enumerate() {
            let Some(di) = di else { continue };
            if -cost[ti * nd + di] < self.opts.iou {
                continue;
            }
            det_taken[di] = true;
            let (b, score) = dets[di];
            let t = &mut self.tracks[ti];
            let z = measure(b);
            let r = measure_var(z[3]);
            t.axes.iter_mut().zip(z).for_each(|(a, z)| a.update(z, r));
            t.streak = if t.since_update == 1 { t.streak + 1 } else { 1 };
            t.confirmed |= t.streak >= self.opts.min_hits;
            t.since_update = 0;
            t.score = *score;
        }
        for (di, (b, score)) in dets.iter().enumerate() {
            if !det_taken[di] {
                self.tracks.push(Track::new(self.next_id, b, *score));
                self.next_id += 1;
            }
        }
        let max_age = self.opts.max_age;
        self.tracks.retain(|t| t.since_update <= max_age);
        let warm = self.frame <= self.opts.min_hits;
        self.tracks
            .iter()
            .filter(|t| t.since_update == 0 && (t.confirmed || warm))
            .map(|t| TrackedBox {
                id: t.id,
                bbox: t.bbox(),
                score: t.score,
            })
            .collect()
    }
}

/// Tracks every frame of `detections` (frames 1 to the last, those without
/// detections included, so that tracks age), as track-file records whose ids
/// are the tracker's.
pub fn track_all(
    detections: &super::tracks::Tracks,
    opts: TrackerOptions,
) -> super::tracks::Tracks {
    let last = detections.frames.keys().next_back().copied().unwrap_or(0);
    let mut tracker = Tracker::new(opts);
    let mut out = super::tracks::Tracks::default();
    for frame in 1..=last {
        let input: Vec<([f64; 4], f64)> = detections
            .at(frame)
            .iter()
            .map(|d| (d.bbox, d.score))
            .collect();
        let boxes = tracker.update(&input);
        if !boxes.is_empty() {
            out.frames.insert(
                frame,
                boxes.into_iter().map(TrackedBox::detection).collect(),
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_moving_at_constant_speed_keeps_its_id_through_a_gap() {
        let mut t = Tracker::new(TrackerOptions::default());
        let mut ids = Vec::new();
        for f in 0..30 {
            let x = 10.0 + 4.0 * f as f64;
            // Frames 12 and 13 miss the detection: the prediction carries it.
            let dets = if f == 12 || f == 13 {
                vec![]
            } else {
                vec![([x, 50.0, x + 20.0, 110.0], 0.9)]
            };
            let out = t.update(&dets);
            if let Some(b) = out.first() {
                ids.push(b.id);
                assert!((b.bbox[0] - x).abs() < 2.0, "frame {f}: {:?}", b.bbox);
            }
        }
        assert!(ids.iter().all(|&i| i == 1), "{ids:?}");
        // Reported at every matched frame: confirmed tracks stay confirmed.
        assert_eq!(ids.len(), 28);
    }

    #[test]
    fn two_crossing_boxes_swap_nothing_and_a_newcomer_waits_for_min_hits() {
        let mut t = Tracker::new(TrackerOptions::default());
        for f in 0..20 {
            let a = 10.0 + 5.0 * f as f64;
            let b = 200.0 - 5.0 * f as f64;
            let mut dets = vec![
                ([a, 0.0, a + 30.0, 80.0], 1.0),
                ([b, 100.0, b + 30.0, 180.0], 1.0),
            ];
            if f >= 10 {
                dets.push(([500.0, 0.0, 530.0, 80.0], 0.5));
            }
            let out = t.update(&dets);
            let by_id = |id| out.iter().find(|o| o.id == id).map(|o| o.bbox);
            assert!((by_id(1).unwrap()[0] - a).abs() < 2.0, "frame {f}");
            assert!((by_id(2).unwrap()[0] - b).abs() < 2.0, "frame {f}");
            // The third appears at frame 10 and is reported from its third match.
            assert_eq!(by_id(3).is_some(), f >= 12, "frame {f}: {out:?}");
        }
    }

    #[test]
    fn iou_of_known_boxes() {
        assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 1.0, 3.0, 3.0]), 1.0 / 7.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[0.0, 0.0, 1.0, 1.0]), 1.0);
    }
}
