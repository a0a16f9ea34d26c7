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
//!
//! Two additions keep a pedestrian's box from flickering off when the
//! detector doubts it for a frame. Detections below `high_score` are not
//! thrown away: they are matched, at a stricter IoU, to the tracks the
//! strong ones left (ByteTrack, Zhang et al. 2022), and start no track. And
//! a confirmed track that still misses is reported on its predicted box for
//! `coast` frames, with score 0.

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
    /// Detections scoring at least this are matched first and start
    /// tracks; weaker ones (from `min_score`) only extend a confirmed track
    /// the strong ones left unmatched (ByteTrack's second association).
    pub high_score: f64,
    /// Least IoU of a weak detection's match.
    pub low_iou: f64,
    /// Frames a confirmed track that missed its detection is still
    /// reported, on its predicted box with score 0 (so a box does not
    /// flicker off for one missed detection); 0 reports matched boxes only.
    pub coast: usize,
}

impl Default for TrackerOptions {
    /// SORT's published settings (`max_age` 1, `min_hits` 3, IoU 0.3), with
    /// `max_age` 3: one missed detection should not end a pedestrian's track,
    /// whose windows need 16 frames. ByteTrack's second association takes
    /// detections from 0.1 at IoU 0.5 (its paper's), below the strong ones
    /// from 0.35 (the detector's own threshold, `DecodeOptions`); one
    /// missed frame is coasted (docs/DECISIONS.md, "Tracks that do not
    /// flicker").
    fn default() -> Self {
        TrackerOptions {
            max_age: 3,
            min_hits: 3,
            iou: 0.3,
            min_score: 0.1,
            high_score: 0.35,
            low_iou: 0.5,
            coast: 1,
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
        let o = self.opts;
        let (high, low): (Vec<_>, Vec<_>) = detections
            .iter()
            .filter(|(b, s)| *s >= o.min_score && b[2] > b[0] && b[3] > b[1])
            .partition(|(_, s)| *s >= o.high_score);
        for t in &mut self.tracks {
            let q = (PROCESS_STD * t.height()).powi(2);
            t.axes.iter_mut().for_each(|a| a.predict(q));
            t.since_update += 1;
        }
        let all: Vec<usize> = (0..self.tracks.len()).collect();
        let (high_taken, left) = self.associate(&all, &high, o.iou);
        // ByteTrack's second association: a weak detection only extends a
        // confirmed track the strong ones left, at a stricter IoU, and
        // starts none (nor confirms a tentative one: clutter would).
        let confirmed: Vec<usize> = left
            .into_iter()
            .filter(|&t| self.tracks[t].confirmed)
            .collect();
        self.associate(&confirmed, &low, o.low_iou);
        for (b, score) in high
            .iter()
            .zip(high_taken)
            .filter(|(_, t)| !t)
            .map(|(d, _)| d)
        {
            self.tracks.push(Track::new(self.next_id, b, *score));
            self.next_id += 1;
        }
        self.tracks.retain(|t| t.since_update <= o.max_age);
        let warm = self.frame <= o.min_hits;
        self.tracks
            .iter()
            .filter_map(|t| {
                let matched = t.since_update == 0 && (t.confirmed || warm);
                let coasting = t.confirmed && (1..=o.coast).contains(&t.since_update);
                (matched || coasting).then(|| TrackedBox {
                    id: t.id,
                    bbox: t.bbox(),
                    score: if matched { t.score } else { 0.0 },
                })
            })
            .collect()
    }

    /// Matches the tracks at `tracks` (indices) to `dets` by the Hungarian
    /// method on IoU, refusing matches below `min_iou`, and updates the
    /// matched tracks; which detections were taken, and the tracks left.
    fn associate(
        &mut self,
        tracks: &[usize],
        dets: &[&([f64; 4], f64)],
        min_iou: f64,
    ) -> (Vec<bool>, Vec<usize>) {
        let (nt, nd) = (tracks.len(), dets.len());
        let cost: Vec<f64> = tracks
            .iter()
            .map(|&ti| self.tracks[ti].bbox())
            .flat_map(|p| dets.iter().map(move |(b, _)| -iou(&p, b)))
            .collect();
        let mut taken = vec![false; nd];
        let mut left = Vec::new();
        for (k, di) in assign(&cost, nt, nd).into_iter().enumerate() {
            let Some(di) = di.filter(|&di| -cost[k * nd + di] >= min_iou) else {
                left.push(tracks[k]);
                continue;
            };
            taken[di] = true;
            self.tracks[tracks[k]].matched(dets[di], self.opts.min_hits);
        }
        (taken, left)
    }
}

impl Track {
    fn matched(&mut self, (b, score): &([f64; 4], f64), min_hits: usize) {
        let z = measure(b);
        let r = measure_var(z[3]);
        self.axes
            .iter_mut()
            .zip(z)
            .for_each(|(a, z)| a.update(z, r));
        self.streak = if self.since_update == 1 {
            self.streak + 1
        } else {
            1
        };
        self.confirmed |= self.streak >= min_hits;
        self.since_update = 0;
        self.score = *score;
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
        // Reported at every matched frame (confirmed tracks stay
        // confirmed) and coasted through the first missed one.
        assert_eq!(ids.len(), 29);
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
    fn a_weak_detection_extends_a_track_but_starts_none() {
        let mut t = Tracker::new(TrackerOptions {
            coast: 0,
            ..TrackerOptions::default()
        });
        let walker = |f: usize| [10.0 + 4.0 * f as f64, 50.0, 30.0 + 4.0 * f as f64, 110.0];
        for f in 0..12 {
            // Frames 5-7 see the walker only weakly; a weak stranger is
            // there throughout.
            let score = if (5..8).contains(&f) { 0.2 } else { 0.9 };
            let out = t.update(&[(walker(f), score), ([400.0, 0.0, 420.0, 60.0], 0.2)]);
            let ids: Vec<u64> = out.iter().map(|b| b.id).collect();
            assert_eq!(ids, vec![1], "frame {f}");
            assert_eq!(out[0].score, score);
        }
        // Strong detections only: the weak frames break the track.
        let mut sort = Tracker::new(TrackerOptions {
            coast: 0,
            min_score: 0.35,
            ..TrackerOptions::default()
        });
        let seen: Vec<bool> = (0..12)
            .map(|f| {
                let s = if (5..8).contains(&f) { 0.2 } else { 0.9 };
                !sort.update(&[(walker(f), s)]).is_empty()
            })
            .collect();
        assert!(!seen[5] && !seen[6] && !seen[7] && seen[8], "{seen:?}");
    }

    #[test]
    fn a_confirmed_track_coasts_through_a_missed_frame_only() {
        let mut t = Tracker::new(TrackerOptions::default());
        let walker = |f: usize| [10.0 + 4.0 * f as f64, 50.0, 30.0 + 4.0 * f as f64, 110.0];
        for f in 0..10 {
            t.update(&[(walker(f), 0.9)]);
        }
        let coasted = t.update(&[]);
        assert_eq!(coasted.len(), 1);
        assert_eq!(coasted[0].score, 0.0);
        assert!(
            (coasted[0].bbox[0] - walker(10)[0]).abs() < 1.0,
            "{coasted:?}"
        );
        assert!(t.update(&[]).is_empty(), "coasted for one frame only");
        // A tentative track is not coasted.
        let mut t = Tracker::new(TrackerOptions::default());
        for _ in 0..5 {
            t.update(&[]);
        }
        t.update(&[(walker(0), 0.9)]);
        assert!(t.update(&[]).is_empty());
    }

    #[test]
    fn iou_of_known_boxes() {
        assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 1.0, 3.0, 3.0]), 1.0 / 7.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[0.0, 0.0, 1.0, 1.0]), 1.0);
    }
}
