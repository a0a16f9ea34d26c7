//! Frame sources: a folder of images (frame k is the k-th file in natural
//! name order, 1-based: `frame_2.jpg` before `frame_10.jpg`, as
//! MOTChallenge's `img1/000001.jpg` and ffmpeg's `%d`), or a video decoded
//! by the `ffmpeg` program into raw RGB. Frames are decoded one at a time.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use crate::error::{Error, Result};

/// One decoded frame: 8-bit RGB, row-major.
#[derive(Clone, Debug)]
pub struct Frame {
    /// 1-based index in the source.
    pub index: usize,
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height · width · 3` bytes.
    pub rgb: Vec<u8>,
}

impl Frame {
    /// One source, one frame size (detector and crop plans are made for the
    /// first): `first` is set by the first frame, later ones must match it.
    ///
    /// # Errors
    /// [`Error::Input`] naming this frame's size and the first's.
    pub fn check_same_size(&self, first: &mut Option<[usize; 2]>) -> Result<()> {
        let size = [self.height, self.width];
        let want = *first.get_or_insert(size);
        if size != want {
            return Err(Error::input(
                "frames",
                format!(
                    "frame {} is {}x{}, but the first frame is {}x{}: one source, one frame size",
                    self.index, size[1], size[0], want[1], want[0]
                ),
            ));
        }
        Ok(())
    }

    /// Decodes an image file (PNG, JPEG, ...) as frame `index`.
    ///
    /// # Errors
    /// [`Error::Data`] naming the file when it is not a readable image or
    /// is over [`MAX_FRAME_SIDE`] per side.
    pub fn read(path: &Path, index: usize) -> Result<Frame> {
        let img = image::open(path)
            .map_err(|e| Error::data(path, format!("not a readable image: {e}")))?
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        if w.max(h) > MAX_FRAME_SIDE {
            return Err(Error::data(
                path,
                format!("{w}×{h} is over {MAX_FRAME_SIDE} per side"),
            ));
        }
        Ok(Frame {
            index,
            width: w,
            height: h,
            rgb: img.into_raw(),
        })
    }

    /// The pixels as `[H, W, 3]` f32 in [0, 1].
    pub fn to_f32(&self) -> Vec<f32> {
        self.rgb.iter().map(|&v| v as f32 / 255.0).collect()
    }
}

/// The largest frame side accepted (8K video is 7,680).
pub const MAX_FRAME_SIDE: usize = 16_384;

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
    /// `ffmpeg` piping raw RGB frames of `width × height`.
    Video {
        /// The video file.
        path: PathBuf,
        /// The running `ffmpeg`.
        child: Child,
        /// Its raw RGB output.
        stdout: ChildStdout,
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Frames read so far.
        next: usize,
        /// Frames per second, as ffprobe reads them.
        fps: Option<f64>,
        /// Frames in the file, as its container says.
        frames: Option<usize>,
    },
}

const FFMPEG_HINT: &str = "the `ffmpeg` program is needed to read video files: install it \
(Debian/Ubuntu: `apt-get install ffmpeg`), or pass a folder of frames with --frames";

fn spawn_error(what: &str, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::NotFound {
        Error::Unsupported(format!("`{what}` was not found: {FFMPEG_HINT}"))
    } else {
        Error::Unsupported(format!("cannot run `{what}`: {e}"))
    }
}

impl FrameSource {
    /// Every `.jpg`, `.jpeg` and `.png` of `dir`, in natural name order
    /// ([`natural_order`]).
    pub fn folder(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            return Err(Error::data(dir, "is not a folder of frames"));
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
            FrameSource::Video { frames, .. } => *frames,
        }
    }

    /// The source's frames per second, where it says.
    pub fn fps(&self) -> Option<f64> {
        match self {
            FrameSource::Folder { fps, .. } | FrameSource::Video { fps, .. } => *fps,
        }
    }

    /// `[width, height]` of the frames: a video's as ffprobe reads it, a
    /// folder's first image's header (frames must all be one size).
    ///
    /// # Errors
    /// [`Error::Data`] naming the first image when its header is unreadable.
    pub fn frame_size(&self) -> Result<[usize; 2]> {
        match self {
            FrameSource::Video { width, height, .. } => Ok([*width, *height]),
            FrameSource::Folder { files, .. } => {
                let p = &files[0];
                let (w, h) = image::image_dimensions(p)
                    .map_err(|e| Error::data(p, format!("not a readable image: {e}")))?;
                Ok([w as usize, h as usize])
            }
        }
    }

    /// A video file, decoded by `ffmpeg` (its size read by `ffprobe`).
    pub fn video(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::data(path, "is not a video file"));
        }
        let probe = Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
            .args([
                "stream=width,height,avg_frame_rate,nb_frames",
                "-of",
                "csv=p=0",
            ])
            .arg(path)
            .output()
            .map_err(|e| spawn_error("ffprobe", e))?;
        let text = String::from_utf8_lossy(&probe.stdout);
        let fields: Vec<&str> = text.trim().split(',').map(str::trim).collect();
        let dims: Vec<usize> = fields
            .iter()
            .take(2)
            .filter_map(|s| s.parse().ok())
            .collect();
        let fps = fields.get(2).and_then(|r| frame_rate(r));
        let frames = fields
            .get(3)
            .and_then(|n| n.parse().ok())
            .filter(|&n| n > 0);
        let [width, height] = dims[..] else {
            return Err(Error::data(
                path,
                format!(
                    "ffprobe finds no video stream: {}",
                    String::from_utf8_lossy(&probe.stderr).trim()
                ),
            ));
        };
        if width == 0 || height == 0 || width.max(height) > MAX_FRAME_SIDE {
            return Err(Error::data(
                path,
                format!("frames of {width}×{height} are outside 1..={MAX_FRAME_SIDE} per side"),
            ));
        }
        let mut child = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| spawn_error("ffmpeg", e))?;
        let stdout = child.stdout.take().expect("piped stdout");
        Ok(FrameSource::Video {
            path: path.to_path_buf(),
            child,
            stdout,
            width,
            height,
            next: 0,
            fps,
            frames,
        })
    }

    /// The next frame, or None at the end.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        match self {
            FrameSource::Folder { files, next, .. } => {
                let Some(p) = files.get(*next) else {
                    return Ok(None);
                };
                *next += 1;
                Frame::read(p, *next).map(Some)
            }
            FrameSource::Video {
                path,
                stdout,
                width,
                height,
                next,
                ..
            } => {
                let mut rgb = vec![0u8; *width * *height * 3];
                let mut got = 0;
                while got < rgb.len() {
                    match stdout.read(&mut rgb[got..]) {
                        Ok(0) => break,
                        Ok(n) => got += n,
                        Err(e) => return Err(Error::io(path.clone(), e)),
                    }
                }
                if got == 0 {
                    return Ok(None);
                }
                if got < rgb.len() {
                    return Err(Error::data(
                        path.clone(),
                        format!(
                            "frame {} ends after {got} of {} bytes",
                            *next + 1,
                            rgb.len()
                        ),
                    ));
                }
                *next += 1;
                Ok(Some(Frame {
                    index: *next,
                    width: *width,
                    height: *height,
                    rgb,
                }))
            }
        }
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

/// ffprobe's `30000/1001` or `25/1` as frames per second.
fn frame_rate(r: &str) -> Option<f64> {
    let (n, d) = r.split_once('/').unwrap_or((r, "1"));
    let (n, d): (f64, f64) = (n.parse().ok()?, d.parse().ok()?);
    let fps = n / d;
    (fps.is_finite() && fps > 0.0).then_some(fps)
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

impl Drop for FrameSource {
    fn drop(&mut self) {
        if let FrameSource::Video { child, .. } = self {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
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
