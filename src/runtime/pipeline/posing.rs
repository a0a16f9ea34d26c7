//! The pose estimator's state across a run: its sessions by crop count,
//! and each track's last estimate, carried with its box over the frames
//! where [`super::PipelineOptions::pose_every`] skips it.

use std::collections::{BTreeMap, HashMap};

use crate::error::Result;
use crate::media::frames::Frame;
use crate::perception::pose::{Pose, PoseEstimator, PoseSession, MAX_CROPS};
use crate::perception::tracks::Detection;
use crate::runtime::backend::Backend;

/// A track's last estimated pose, the box it was estimated in, and the
/// frames since.
struct Held {
    pose: Pose,
    bbox: [f64; 4],
    age: usize,
}

pub(super) struct Posing {
    pub(super) estimator: PoseEstimator,
    /// Sessions by crop count ([`rows_for`]), planned on first use or by
    /// [`Posing::prepare`].
    sessions: BTreeMap<usize, PoseSession>,
    /// A track's pose is estimated on every `every`-th frame it is seen.
    every: usize,
    held: HashMap<String, Held>,
}

/// The session size that holds `n` crops: exact up to 8 (the usual street,
/// where padding would be a third of the work), then powers of two.
fn rows_for(n: usize) -> usize {
    match n {
        0..=8 => n.max(1),
        _ => n.next_power_of_two().min(MAX_CROPS),
    }
}

/// The CPU's session for 1 to 8 crops, where it runs only those given
/// ([`PoseSession::runs_fewer`]).
const FEWER_ROWS: usize = 8;

/// Every session size [`rows_for`] gives.
fn all_rows() -> Vec<usize> {
    let mut v: Vec<usize> = (1..=8).collect();
    v.extend((4..).map(|i| 1usize << i).take_while(|&r| r <= MAX_CROPS));
    v
}

impl Posing {
    pub(super) fn new(estimator: PoseEstimator, every: usize) -> Self {
        Posing {
            estimator,
            sessions: BTreeMap::new(),
            every: every.max(1),
            held: HashMap::new(),
        }
    }

    /// Forgets the carried poses (a new source).
    pub(super) fn forget_poses(&mut self) {
        self.held.clear();
    }

    /// Forgets the sessions (planned again on the next backend); the
    /// carried poses stay.
    pub(super) fn forget_sessions(&mut self) {
        self.sessions.clear();
    }

    /// Sessions planned, and tracks whose pose is carried.
    pub(super) fn held(&self) -> (usize, usize) {
        (self.sessions.len(), self.held.len())
    }

    /// Plans every session size [`Posing::rows`] may pick for
    /// `[height, width]` frames.
    pub(super) fn prepare(&mut self, backend: &Backend, size: [usize; 2]) -> Result<()> {
        for n in all_rows() {
            let rows = self.rows(backend, n, size)?;
            self.session(backend, rows, size)?;
        }
        Ok(())
    }

    /// The session size that runs `n` crops: [`rows_for`], or on the CPU
    /// the [`FEWER_ROWS`] session where it runs only the crops given: one
    /// session's memory instead of eight (each holds its reads for every
    /// crop it may run, 1.4 MB a crop).
    fn rows(&mut self, backend: &Backend, n: usize, size: [usize; 2]) -> Result<usize> {
        let rows = rows_for(n);
        if rows >= FEWER_ROWS || backend.is_gpu() {
            return Ok(rows);
        }
        let fewer = self.session(backend, FEWER_ROWS, size)?.runs_fewer();
        Ok(if fewer { FEWER_ROWS } else { rows })
    }

    fn session(
        &mut self,
        backend: &Backend,
        rows: usize,
        size: [usize; 2],
    ) -> Result<&mut PoseSession> {
        // Planned again for frames of another size (the next video of a fleet).
        if self
            .sessions
            .get(&rows)
            .is_some_and(|s| s.frame_size() != size)
        {
            self.sessions.remove(&rows);
        }
        Ok(match self.sessions.entry(rows) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                e.insert(self.estimator.session(backend, rows, size)?)
            }
        })
    }

    /// Every box's pose, in `tracks`' order: estimated (all of them in one
    /// submission per `MAX_CROPS`) for the tracks that are due, carried
    /// with its box for the others.
    pub(super) fn estimate(
        &mut self,
        backend: &Backend,
        frame: &Frame,
        tracks: &[Detection],
    ) -> Result<Vec<Pose>> {
        let due: Vec<bool> = tracks
            .iter()
            .map(|d| {
                self.held
                    .get(&d.track)
                    .is_none_or(|h| h.age + 1 >= self.every)
            })
            .collect();
        let boxes: Vec<[f32; 4]> = tracks
            .iter()
            .zip(&due)
            .filter(|(_, &due)| due)
            .map(|(d, _)| d.bbox.map(|v| v as f32))
            .collect();
        let mut fresh = Vec::with_capacity(boxes.len());
        let size = [frame.height, frame.width];
        for chunk in boxes.chunks(MAX_CROPS) {
            let rows = self.rows(backend, chunk.len(), size)?;
            let s = self.session(backend, rows, size)?;
            fresh.extend(s.estimate(frame, chunk)?);
        }
        let mut fresh = fresh.into_iter();
        let mut held = HashMap::with_capacity(tracks.len());
        let mut out = Vec::with_capacity(tracks.len());
        for (d, due) in tracks.iter().zip(due) {
            let h = match (due, self.held.remove(&d.track)) {
                (false, Some(h)) => Held {
                    pose: carried(&h.pose, h.bbox, d.bbox),
                    bbox: d.bbox,
                    age: h.age + 1,
                },
                _ => Held {
                    pose: fresh.next().expect("one estimate per due track"),
                    bbox: d.bbox,
                    age: 0,
                },
            };
            out.push(h.pose);
            held.insert(d.track.clone(), h);
        }
        // Tracks not seen at this frame are estimated afresh when they return.
        self.held = held;
        Ok(out)
    }
}

/// `pose`, estimated in box `from`, moved and scaled with its box to `to`.
fn carried(pose: &Pose, from: [f64; 4], to: [f64; 4]) -> Pose {
    let centre = |b: [f64; 4]| [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
    let (c0, c1) = (centre(from), centre(to));
    let scale = (to[3] - to[1]) / (from[3] - from[1]).max(1e-6);
    pose.map(|k| crate::perception::pose::Keypoint {
        x: ((f64::from(k.x) - c0[0]) * scale + c1[0]) as f32,
        y: ((f64::from(k.y) - c0[1]) * scale + c1[1]) as f32,
        ..k
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_sizes_cover_every_crop_count() {
        for n in 1..=MAX_CROPS {
            let r = rows_for(n);
            assert!(r >= n && all_rows().contains(&r), "{n} crops: {r} rows");
        }
        assert_eq!(rows_for(6), 6);
    }

    #[test]
    fn a_carried_pose_moves_and_scales_with_its_box() {
        let k = |x, y| crate::perception::pose::Keypoint { x, y, score: 0.5 };
        let pose: Pose = [k(20.0, 10.0); 17];
        let moved = carried(&pose, [10.0, 0.0, 20.0, 40.0], [110.0, 0.0, 130.0, 80.0]);
        // 5 px right of the centre (15, 20) and 10 above it, twice as large.
        assert_eq!((moved[0].x, moved[0].y, moved[0].score), (130.0, 20.0, 0.5));
    }
}
