//! A whole frame source through the detector, `batch` frames per run: the
//! boxes as MOTChallenge-style detections by 1-based frame.

use super::{DecodeOptions, Detector, DetectorSession};
use crate::error::Result;
use crate::media::frames::{Frame, FrameSource, READ_AHEAD};
use crate::perception::tracks::{Detection, Tracks};
use crate::runtime::backend::Backend;

/// What [`detect_source`] is told.
#[derive(Clone, Copy, Debug)]
pub struct DetectOptions {
    /// Frames per run.
    pub batch: usize,
    /// Which boxes are kept.
    pub decode: DecodeOptions,
    /// Use every Nth frame (the others get no detections).
    pub stride: usize,
}

/// Detects in every frame of `source`: the boxes by 1-based frame (ids
/// `det0`, `det1`, ... per frame). `on_frame` sees each frame with its
/// detections as it is done (progress, overlays); its error stops the run.
///
/// # Errors
/// The frame source's errors, a frame whose size differs from the first
/// (naming both), and the session's.
pub fn detect_source(
    det: &Detector,
    backend: &Backend,
    source: &mut FrameSource,
    opts: &DetectOptions,
    mut on_frame: impl FnMut(&Frame, &[Detection]) -> Result<()>,
) -> Result<Tracks> {
    let mut run = Run {
        det,
        backend,
        opts,
        session: None,
        out: Tracks::default(),
    };
    let batch = opts.batch.max(1);
    // Decoding (a folder's JPEG files, a video's pipe) overlaps detection.
    source.read_ahead(batch + READ_AHEAD, |frames| {
        let mut pending: Vec<Frame> = Vec::with_capacity(batch);
        let mut first: Option<[usize; 2]> = None;
        while let Some(frame) = frames.next_frame()? {
            frame.check_same_size(&mut first)?;
            if (frame.index - 1) % opts.stride.max(1) != 0 {
                continue;
            }
            pending.push(frame);
            if pending.len() == batch {
                run.batch(&pending, &mut on_frame)?;
                pending.clear();
            }
        }
        if !pending.is_empty() {
            run.batch(&pending, &mut on_frame)?;
        }
        Ok(run.out)
    })
}

/// The session (planned for the first frame's size) and what it found.
struct Run<'a> {
    det: &'a Detector,
    backend: &'a Backend,
    opts: &'a DetectOptions,
    session: Option<DetectorSession>,
    out: Tracks,
}

impl Run<'_> {
    fn batch(
        &mut self,
        frames: &[Frame],
        on_frame: &mut impl FnMut(&Frame, &[Detection]) -> Result<()>,
    ) -> Result<()> {
        let s = match &mut self.session {
            Some(s) => s,
            None => self.session.insert(self.det.session(
                self.backend,
                self.opts.batch,
                [frames[0].height, frames[0].width],
            )?),
        };
        let refs: Vec<&Frame> = frames.iter().collect();
        for (f, boxes) in frames.iter().zip(s.detect(&refs, &self.opts.decode)?) {
            let dets = as_detections(&boxes);
            on_frame(f, &dets)?;
            if !dets.is_empty() {
                self.out.frames.insert(f.index, dets);
            }
        }
        Ok(())
    }
}

/// One frame's boxes as track-file records, ids `det0`, `det1`, ... in order.
pub fn as_detections(boxes: &[super::BoxDetection]) -> Vec<Detection> {
    boxes
        .iter()
        .enumerate()
        .map(|(i, b)| Detection {
            track: format!("det{i}"),
            bbox: b.bbox,
            score: f64::from(b.score),
        })
        .collect()
}

/// The detector on frames handed over one at a time, of any size (the
/// bindings' `detect`): planned for the first frame's size and planned
/// again only when the size changes, so a camera's frames reuse one plan.
pub struct FrameDetector {
    detector: Detector,
    backend: Backend,
    /// Which boxes are kept.
    pub decode: DecodeOptions,
    session: Option<DetectorSession>,
}

impl FrameDetector {
    /// `detector` on `backend`; nothing is planned until the first frame.
    pub fn new(detector: Detector, backend: Backend, decode: DecodeOptions) -> Self {
        FrameDetector {
            detector,
            backend,
            decode,
            session: None,
        }
    }

    /// The detector.
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// The boxes kept in `frame`, best first.
    ///
    /// # Errors
    /// A frame outside `media::frame::check_frame_size`'s limits, and the
    /// session's errors.
    pub fn detect(&mut self, frame: &Frame) -> Result<Vec<super::BoxDetection>> {
        crate::media::frame::check_frame_size(frame.width, frame.height)
            .map_err(|why| crate::Error::input("frame", why))?;
        let size = [frame.height, frame.width];
        let s = match &mut self.session {
            Some(s) if s.frame == size => s,
            _ => self
                .session
                .insert(self.detector.session(&self.backend, 1, size)?),
        };
        Ok(s.detect(&[frame], &self.decode)?.remove(0))
    }
}
