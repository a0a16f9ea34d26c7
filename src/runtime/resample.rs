//! A track's window in time, not in frames: the model learned T frames
//! `1/fps` apart (its config's `fps`, docs/FORMAT.md), so each window is T
//! sample times ending at the newest frame, `1/fps` apart, placed among
//! the frames the track was actually seen in. A camera at 10, 15, 25 or
//! 60 fps, or one that drops frames, then gives windows that span what the
//! model learned (docs/STREAMING.md, "Windows").

/// Where one sample time falls among a track's observations (oldest
/// first): between `before` and `after` (equal where it falls on one),
/// `weight` of the way from the first to the second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Sample {
    pub before: usize,
    pub after: usize,
    pub weight: f64,
}

impl Sample {
    /// The observation nearest in time (the earlier one at a tie): what a
    /// value that cannot be blended (a crop, a detected sign) takes.
    pub fn nearest(&self) -> usize {
        if self.weight > 0.5 {
            self.after
        } else {
            self.before
        }
    }

    /// `a` and `b` (the values at `before` and `after`) blended.
    pub fn blend(&self, a: f64, b: f64) -> f64 {
        if self.before == self.after || self.weight == 0.0 {
            a
        } else if self.weight == 1.0 {
            b
        } else {
            a + (b - a) * self.weight
        }
    }
}

/// Sample times closer than this share of a model frame to an observation
/// are that observation: a source at the model's rate gives its own frames,
/// bit for bit, whatever rounding its timestamps carry.
const SNAP: f64 = 1e-3;

/// The `frames` sample times ending at `now`, `1/fps` s apart, placed among
/// `times` (ascending, the last at or before `now`), oldest first; `None`
/// while the observations do not reach back to the first sample.
pub(crate) fn place(times: &[f64], now: f64, frames: usize, fps: f64) -> Option<Vec<Sample>> {
    let snap = SNAP / fps;
    let first = now - (frames.saturating_sub(1)) as f64 / fps;
    if frames == 0 || times.first().is_none_or(|&t0| t0 > first + snap) {
        return None;
    }
    let mut out = Vec::with_capacity(frames);
    let mut i = 0;
    for k in 0..frames {
        let s = first + k as f64 / fps;
        // The last observation at or before s (within the snap).
        while i + 1 < times.len() && times[i + 1] <= s + snap {
            i += 1;
        }
        let sample = if (times[i] - s).abs() <= snap || i + 1 == times.len() {
            Sample {
                before: i,
                after: i,
                weight: 0.0,
            }
        } else {
            let w = (s - times[i]) / (times[i + 1] - times[i]);
            Sample {
                before: i,
                after: i + 1,
                weight: w.clamp(0.0, 1.0),
            }
        };
        out.push(sample);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::{place, Sample};

    fn at(i: usize) -> Sample {
        Sample {
            before: i,
            after: i,
            weight: 0.0,
        }
    }

    #[test]
    fn a_source_at_the_model_rate_gives_its_own_frames() {
        let times: Vec<f64> = (0..20).map(|k| k as f64 / 30.0).collect();
        let s = place(&times, times[19], 16, 30.0).unwrap();
        assert_eq!(s, (4..20).map(at).collect::<Vec<_>>());
        assert!(place(&times[5..], times[19], 16, 30.0).is_none());
    }

    #[test]
    fn a_slower_source_is_interpolated_between_its_frames() {
        // 10 fps: a 16-frame window at 30 fps spans 0.5 s, six frames.
        let times: Vec<f64> = (0..6).map(|k| k as f64 / 10.0).collect();
        let s = place(&times, 0.5, 16, 30.0).unwrap();
        assert_eq!(s[0], at(0));
        assert_eq!((s[1].before, s[1].after), (0, 1));
        assert!((s[1].weight - 1.0 / 3.0).abs() < 1e-9);
        assert_eq!(s[3], at(1));
        assert_eq!(s[15], at(5));
        assert_eq!(s[2].nearest(), 1);
        assert!((s[2].blend(10.0, 16.0) - 14.0).abs() < 1e-9);
        assert!(place(&times[1..], 0.5, 16, 30.0).is_none());
    }

    #[test]
    fn a_dropped_frame_is_bridged() {
        let times = [0.0, 0.1, 0.3, 0.4, 0.5];
        let s = place(&times, 0.5, 16, 30.0).unwrap();
        let mid = s[6]; // 0.2 s: halfway between 0.1 and 0.3
        assert_eq!((mid.before, mid.after), (1, 2));
        assert!((mid.weight - 0.5).abs() < 1e-9);
        assert_eq!((s[5].nearest(), s[7].nearest()), (1, 2));
    }
}
