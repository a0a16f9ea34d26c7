//! Orientation as a camera gives it: JAAD's annotated orientation replaced,
//! frame by frame, by draws from the estimator's measured confusion matrix,
//! to estimate what a model trained on annotations scores from pixels
//! (docs/JAAD.md, "From a camera").

use std::path::Path;

use super::sequences::Window;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// The orientation bits of `FrameContext::appearance` (front, back, left,
/// right: `APPEARANCE`'s first four).
const ORIENTATION_BITS: u16 = 0b1111;

/// How often the estimator says each orientation (front, back, left,
/// right, none) of a pedestrian labelled each (front, back, left, right).
#[derive(Clone, Debug, PartialEq)]
pub struct Confusion {
    counts: [[u32; 5]; 4],
}

/// The header of a confusion file.
pub const HEADER: &str = "label,front,back,left,right,none";

impl Confusion {
    /// The estimator's on the 258 labelled vtest pedestrians, each scored
    /// by thresholds fitted without its track (docs/POSE.md, "Orientation,
    /// measured").
    pub fn vtest() -> Self {
        Confusion {
            counts: [
                [91, 1, 2, 0, 0],
                [3, 93, 1, 0, 0],
                [0, 5, 36, 0, 0],
                [0, 1, 0, 25, 0],
            ],
        }
    }

    /// From counts; every row needs one.
    pub fn new(counts: [[u32; 5]; 4]) -> Result<Self> {
        if let Some(k) = counts.iter().position(|r| r.iter().sum::<u32>() == 0) {
            let label = ["front", "back", "left", "right"][k];
            return Err(Error::field(
                "Confusion",
                format!("the row of `{label}` counts nothing"),
            ));
        }
        Ok(Confusion { counts })
    }

    /// A CSV of counts: [`HEADER`], then one row per label (front, back,
    /// left, right, in any order).
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        if lines.next().map(str::trim) != Some(HEADER) {
            return Err(Error::data(path, format!("the header must be `{HEADER}`")));
        }
        let mut counts = [[0u32; 5]; 4];
        let mut seen = [false; 4];
        for (n, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let bad = || {
                Error::data(
                    path,
                    format!("line {}: `{line}`: a label and 5 counts", n + 2),
                )
            };
            let k = ["front", "back", "left", "right"]
                .iter()
                .position(|l| f.first() == Some(l))
                .ok_or_else(bad)?;
            if f.len() != 6 || seen[k] {
                return Err(bad());
            }
            for (c, v) in counts[k].iter_mut().zip(&f[1..]) {
                *c = v.parse().map_err(|_| bad())?;
            }
            seen[k] = true;
        }
        if seen.contains(&false) {
            return Err(Error::data(
                path,
                "needs a row for each of front, back, left and right",
            ));
        }
        Confusion::new(counts).map_err(|e| Error::data(path, e.to_string()))
    }

    /// Draws an estimate for a pedestrian labelled `label` (0–3): 0–3, or
    /// 4 for none.
    fn draw(&self, label: usize, rng: &mut Rng) -> usize {
        let row = &self.counts[label];
        let total: u32 = row.iter().sum();
        let mut at = (f64::from(rng.unit()) * f64::from(total)) as u32;
        for (j, &c) in row.iter().enumerate() {
            if at < c {
                return j;
            }
            at -= c;
        }
        4
    }

    /// Replaces each annotated orientation of `windows`' frames by a draw
    /// (seeded); frames with none annotated keep none.
    pub fn redraw(&self, windows: &mut [Window], seed: u64) {
        let mut rng = Rng::new(seed);
        for frame in windows.iter_mut().flat_map(|w| w.context.iter_mut()) {
            let bits = frame.appearance & ORIENTATION_BITS;
            if bits.count_ones() != 1 {
                continue;
            }
            let drawn = self.draw(bits.trailing_zeros() as usize, &mut rng);
            frame.appearance &= !ORIENTATION_BITS;
            if drawn < 4 {
                frame.appearance |= 1 << drawn;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::context::FrameContext;

    fn window(appearance: &[u16]) -> Window {
        Window {
            video: "v".into(),
            pedestrian: "p".into(),
            start_frame: 0,
            label: 0,
            boxes: vec![[0.0; 4]; appearance.len()],
            actions: vec![0; appearance.len()],
            context: appearance
                .iter()
                .map(|&a| FrameContext {
                    appearance: a,
                    ..FrameContext::default()
                })
                .collect(),
            poses: Vec::new(),
        }
    }

    #[test]
    fn draws_follow_the_rows_and_keep_the_other_flags() {
        // Left is read back 1 time in 4, right always right.
        let c = Confusion::new([
            [1, 0, 0, 0, 0],
            [0, 1, 0, 0, 0],
            [0, 1, 3, 0, 0],
            [0, 0, 0, 1, 0],
        ])
        .unwrap();
        let carrying = 1 << 5;
        let mut ws = vec![
            window(&[0b0100 | carrying; 4000]),
            window(&[0b1000, 0, 0b0011]),
        ];
        c.redraw(&mut ws, 7);
        let back = ws[0]
            .context
            .iter()
            .filter(|f| f.appearance & 0b1111 == 0b0010)
            .count();
        assert!((900..1100).contains(&back), "{back} of 4000 read back");
        assert!(ws[0].context.iter().all(|f| f.appearance & carrying != 0));
        let rest: Vec<u16> = ws[1].context.iter().map(|f| f.appearance).collect();
        // None annotated, or two at once: left as they are.
        assert_eq!(rest, vec![0b1000, 0, 0b0011]);
        let mut again = vec![window(&[0b0100 | carrying; 4000])];
        c.redraw(&mut again, 7);
        assert_eq!(again[0].context, ws[0].context, "seeded");
    }

    #[test]
    fn a_confusion_file_is_checked() {
        let dir = std::env::temp_dir().join(format!("vitped-noise-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.csv");
        let rows = "front,1,0,0,0,0\nback,0,1,0,0,0\nleft,0,1,3,0,0\nright,0,0,0,1,0\n";
        std::fs::write(&path, format!("{HEADER}\n{rows}")).unwrap();
        assert!(Confusion::read(&path).is_ok());
        std::fs::write(&path, format!("{HEADER}\nfront,1,0,0,0,0\n")).unwrap();
        assert!(Confusion::read(&path)
            .unwrap_err()
            .to_string()
            .contains("each of"));
        std::fs::write(&path, format!("{HEADER}\nfront,1,0,x,0,0\n")).unwrap();
        assert!(Confusion::read(&path)
            .unwrap_err()
            .to_string()
            .contains("line 2"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
