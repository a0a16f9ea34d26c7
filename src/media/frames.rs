//! Frame sources: a folder of images (frame k is the k-th file in natural
//! name order, 1-based: `frame_2.jpg` before `frame_10.jpg`, as
//! MOTChallenge's `img1/000001.jpg` and ffmpeg's `%d`), or a video decoded
//! by the `ffmpeg` program into raw RGB. Frames are decoded one at a time,
//! on the caller's thread or a few ahead on one of their own
//! ([`FrameSource::read_ahead`]).

use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver};

pub use super::frame::{check_frame_size, Frame, MAX_FRAME_PIXELS, MAX_FRAME_SIDE};
use super::live::{Live, LiveOptions};
use super::video::Video;
use crate::error::{Error, Result};

/// Where frames come from.
pub enum FrameSource {
    /// Image files, in natural name order.
    Folder {
        /// The image files, in natural name order.
        files: Vec<PathBuf>,
        /// Files read so far.
        next: usize,
        /// Frames per second, where the folder's `../seqinfo.ini`
        /// (MOTChallenge) gives it.
        fps: Option<f64>,
    },
    /// A video probed by `ffprobe` and decoded by `ffmpeg` ([`Video`]).
    Video(Box<Video>),
    /// A stream, a camera or a pipe read live by `ffmpeg` ([`Live`]).
    Live(Box<Live>),
}

impl FrameSource {
    /// Every `.jpg`, `.jpeg` and `.png` of `dir`, in natural name order
    /// ([`natural_order`]).
    pub fn folder(dir: &Path) -> Result<Self> {
        if !dir.exists() {
            return Err(Error::Missing {
                path: dir.to_path_buf(),
                hint: "`FrameSource::folder` reads a folder of .jpg/.png frames".into(),
            });
        }
        if !dir.is_dir() {
            return Err(Error::data(
                dir,
                "is a file, not a folder of frames: read a video with `FrameSource::video`",
            ));
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|x| x.to_str()).is_some_and(|x| {
                    matches!(x.to_ascii_lowercase().as_str(), "jpg" | "jpeg" | "png")
                })
            })
            .collect();
        files.sort_by(|a, b| natural_order(&a.to_string_lossy(), &b.to_string_lossy()));
        if files.is_empty() {
            return Err(Error::data(dir, "holds no .jpg, .jpeg or .png frames"));
        }
        let fps = dir
            .parent()
            .and_then(|d| seqinfo_rate(&d.join("seqinfo.ini")));
        Ok(FrameSource::Folder {
            files,
            next: 0,
            fps,
        })
    }

    /// Frames in the source, where known before reading them (a folder's
    /// files; a video's count as its container says).
    pub fn len_hint(&self) -> Option<usize> {
        match self {
            FrameSource::Folder { files, .. } => Some(files.len()),
            FrameSource::Video(v) => v.probe.frames,
            FrameSource::Live(_) => None,
        }
    }

    /// A live source ([`Live::open`]): a URL, `-` for standard input, a
    /// V4L2 camera, a named pipe, or a file read at its own rate.
    pub fn live(name: &str, opts: LiveOptions) -> Result<Self> {
        Ok(FrameSource::Live(Box::new(Live::open(name, opts)?)))
    }

    /// The live source, where this is one.
    pub fn as_live(&mut self) -> Option<&mut Live> {
        match self {
            FrameSource::Live(l) => Some(l),
            _ => None,
        }
    }

    /// Whether this is a live source ([`Live`]).
    pub fn is_live(&self) -> bool {
        matches!(self, FrameSource::Live(_))
    }

    /// A live source's count of the frames it took so far, those dropped
    /// included (`None` for the others).
    pub fn live_read(&self) -> Option<usize> {
        match self {
            FrameSource::Live(l) => Some(l.read()),
            _ => None,
        }
    }

    /// Frames a live source dropped because the caller was behind (0 for
    /// the others).
    pub fn dropped(&self) -> usize {
        match self {
            FrameSource::Live(l) => l.dropped(),
            _ => 0,
        }
    }

    /// The source's frames per second, where it says.
    pub fn fps(&self) -> Option<f64> {
        match self {
            FrameSource::Folder { fps, .. } => *fps,
            FrameSource::Video(v) => v.probe.fps,
            FrameSource::Live(l) => l.fps,
        }
    }

    /// `[width, height]` of the frames: a video's as ffprobe reads it, a
    /// folder's first image's header (frames must all be one size).
    ///
    /// # Errors
    /// [`Error::Data`] naming the first image when its header is unreadable.
    pub fn frame_size(&self) -> Result<[usize; 2]> {
        match self {
            FrameSource::Video(v) => Ok([v.probe.width, v.probe.height]),
            FrameSource::Live(l) => Ok([l.width, l.height]),
            FrameSource::Folder { files, .. } => {
                let p = &files[0];
                let (w, h) = image::image_dimensions(p)
                    .map_err(|e| Error::data(p, format!("not a readable image: {e}")))?;
                Ok([w as usize, h as usize])
            }
        }
    }

    /// A video file, probed by `ffprobe` and decoded by `ffmpeg`
    /// ([`Video::open`]); with `strict`, decode problems and a short file
    /// are errors, else [`FrameSource::warnings`].
    pub fn video(path: &Path, strict: bool) -> Result<Self> {
        Ok(FrameSource::Video(Box::new(Video::open(path, strict)?)))
    }

    /// What was wrong with the source, once read to its end (a video's
    /// decode problems, or fewer frames than it announced; a live
    /// source's corrupt packets and size changes, each with its frame).
    pub fn warnings(&self) -> Vec<String> {
        match self {
            FrameSource::Folder { .. } => Vec::new(),
            FrameSource::Video(v) => v.warnings().to_vec(),
            FrameSource::Live(l) => l.warnings(),
        }
    }

    /// Times the frames at `fps` instead of the rate the source says.
    pub fn set_fps(&mut self, rate: f64) {
        match self {
            FrameSource::Folder { fps, .. } => *fps = Some(rate),
            FrameSource::Video(v) => v.probe.fps = Some(rate),
            FrameSource::Live(l) => l.fps = Some(rate),
        }
    }

    /// The next frame, or None at the end; timed at the source's rate
    /// where it says one (ffmpeg hands a video's frames over at a constant
    /// rate), untimed otherwise.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        let fps = self.fps();
        let frame = match self {
            FrameSource::Folder { files, next, .. } => {
                let Some(p) = files.get(*next) else {
                    return Ok(None);
                };
                *next += 1;
                Frame::read(p, *next)?
            }
            FrameSource::Video(v) => match v.next_frame()? {
                Some(f) => f,
                None => return Ok(None),
            },
            FrameSource::Live(l) => return l.next_frame(),
        };
        Ok(Some(match (frame.time, fps) {
            (None, Some(f)) => {
                let t = (frame.index - 1) as f64 / f;
                frame.at(t)
            }
            _ => frame,
        }))
    }
}

/// Frames decoded past what the reader's caller holds, at most, by
/// [`FrameSource::read_ahead`]'s users: enough that decoding overlaps the
/// detector, few enough that memory stays flat.
pub const READ_AHEAD: usize = 2;

/// A [`FrameSource`] being read on a thread of its own
/// ([`FrameSource::read_ahead`]): the frames in order, then the end or the
/// first error.
pub struct Ahead<'a> {
    from: AheadFrom<'a>,
}

enum AheadFrom<'a> {
    Thread(Receiver<Result<Option<Frame>>>),
    /// A live source reads on a thread of its own, and drops what waits
    /// too long: read from it directly.
    Live(&'a mut Live),
}

impl Ahead<'_> {
    /// What [`FrameSource::next_frame`] gives, decoded already where the
    /// reader is ahead.
    ///
    /// # Errors
    /// The source's.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        match &mut self.from {
            // The reader ends its sends with the end or an error.
            AheadFrom::Thread(frames) => frames.recv().unwrap_or(Ok(None)),
            AheadFrom::Live(l) => l.next_frame(),
        }
    }
}

impl FrameSource {
    /// Runs `body` with the frames read (decoded) on a thread of its own,
    /// at most `ahead` before `body` takes them: decoding overlaps whatever
    /// `body` does with each frame, and memory stays bounded. The reader
    /// stops when `body` returns, at its next frame.
    pub fn read_ahead<R>(&mut self, ahead: usize, body: impl FnOnce(&mut Ahead) -> R) -> R {
        if let FrameSource::Live(l) = self {
            return body(&mut Ahead {
                from: AheadFrom::Live(l),
            });
        }
        std::thread::scope(|scope| {
            // Made in here, so `body`'s end drops the queue's far end, and
            // the reader stops, before the scope waits for it.
            let (to_body, frames) = sync_channel(ahead.max(1));
            scope.spawn(move || loop {
                let next = self.next_frame();
                let more = matches!(next, Ok(Some(_)));
                if to_body.send(next).is_err() || !more {
                    return;
                }
            });
            body(&mut Ahead {
                from: AheadFrom::Thread(frames),
            })
        })
    }
}

/// Orders names as people count: runs of digits compare by value
/// (`frame_2` < `frame_10`), the rest by character; ties (`01` and `1`) by
/// the text itself, so the order is total.
pub fn natural_order(a: &str, b: &str) -> std::cmp::Ordering {
    fn runs(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let mut digit = None;
        for (i, c) in s.char_indices() {
            let d = c.is_ascii_digit();
            if digit.is_some_and(|p| p != d) {
                out.push((digit.unwrap_or(false), &s[start..i]));
                start = i;
            }
            digit = Some(d);
        }
        if start < s.len() {
            out.push((digit.unwrap_or(false), &s[start..]));
        }
        out
    }
    let (ra, rb) = (runs(a), runs(b));
    for (x, y) in ra.iter().zip(&rb) {
        let o = match (x, y) {
            ((true, x), (true, y)) => {
                let (x, y) = (x.trim_start_matches('0'), y.trim_start_matches('0'));
                x.len().cmp(&y.len()).then_with(|| x.cmp(y))
            }
            ((_, x), (_, y)) => x.cmp(y),
        };
        if o.is_ne() {
            return o;
        }
    }
    ra.len().cmp(&rb.len()).then_with(|| a.cmp(b))
}

/// MOTChallenge's `seqinfo.ini` `frameRate=`, where there is one.
fn seqinfo_rate(ini: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(ini).ok()?;
    text.lines()
        .filter_map(|l| l.split_once('='))
        .find(|(k, _)| k.trim().eq_ignore_ascii_case("framerate"))
        .and_then(|(_, v)| v.trim().parse().ok())
        .filter(|f: &f64| f.is_finite() && *f > 0.0)
}

#[cfg(test)]
mod tests {
    use super::natural_order;

    #[test]
    fn names_with_numbers_sort_as_counted() {
        let mut v = vec!["frame_10.jpg", "frame_2.jpg", "frame_1.jpg", "frame_11.jpg"];
        v.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            v,
            ["frame_1.jpg", "frame_2.jpg", "frame_10.jpg", "frame_11.jpg"]
        );
        let mut w = vec!["000010.jpg", "000002.jpg", "b1.png", "a10.png", "a9.png"];
        w.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            w,
            ["000002.jpg", "000010.jpg", "a9.png", "a10.png", "b1.png"]
        );
        assert!(natural_order("x01", "x1").is_ne());
    }
}
