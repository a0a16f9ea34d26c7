//! Frame sources: a folder of images (frame k is the k-th file in name
//! order, 1-based, as MOTChallenge's `img1/000001.jpg`), or a video decoded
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
    /// Image files, in name order.
    Folder {
        /// The image files, in name order.
        files: Vec<PathBuf>,
        /// Files read so far.
        next: usize,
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
    /// Every `.jpg`, `.jpeg` and `.png` of `dir`, sorted by name.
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
        files.sort();
        if files.is_empty() {
            return Err(Error::data(dir, "holds no .jpg, .jpeg or .png frames"));
        }
        Ok(FrameSource::Folder { files, next: 0 })
    }

    /// A video file, decoded by `ffmpeg` (its size read by `ffprobe`).
    pub fn video(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::data(path, "is not a video file"));
        }
        let probe = Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
            .args(["stream=width,height", "-of", "csv=p=0"])
            .arg(path)
            .output()
            .map_err(|e| spawn_error("ffprobe", e))?;
        let text = String::from_utf8_lossy(&probe.stdout);
        let dims: Vec<usize> = text
            .trim()
            .split(',')
            .filter_map(|s| s.trim().parse().ok())
            .collect();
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
        })
    }

    /// The next frame, or None at the end.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        match self {
            FrameSource::Folder { files, next } => {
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

impl Drop for FrameSource {
    fn drop(&mut self) {
        if let FrameSource::Video { child, .. } = self {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
