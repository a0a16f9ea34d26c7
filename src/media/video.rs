//! Video files through the `ffprobe` and `ffmpeg` programs: probed before
//! anything is decoded (a real container with a video stream, or a clear
//! refusal), decoded into raw RGB through a pipe, and what ffmpeg says while
//! decoding is read, so a damaged or truncated file is reported, not
//! silently shortened.

use std::io::{BufRead, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStderr, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use super::frame::Frame;
use crate::error::{Error, Result};

/// How to install ffmpeg, for every message that needs it.
pub const FFMPEG_INSTALL: &str = "Debian/Ubuntu: `apt-get install ffmpeg`";

/// Asks the kernel to kill the child when the thread that starts it ends
/// (Linux's `PR_SET_PDEATHSIG`), so that no ffmpeg outlives a process that
/// is killed; start children from a thread that lives as long as they do.
pub fn kill_with_parent(cmd: &mut Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: prctl is async-signal-safe and touches no memory of ours.
        unsafe {
            cmd.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = cmd;
}

/// Starts `ffmpeg` as `cmd` says, its frames and its messages piped to
/// us, dying with this process ([`kill_with_parent`]).
pub(crate) fn spawn_ffmpeg(cmd: &mut Command) -> Result<(Child, ChildStdout, ChildStderr)> {
    kill_with_parent(cmd);
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| spawn_error("ffmpeg", e))?;
    let stdout = child.stdout.take().expect("piped stdout");
    let stderr = child.stderr.take().expect("piped stderr");
    Ok((child, stdout, stderr))
}

pub(crate) fn spawn_error(what: &str, e: std::io::Error) -> Error {
    if e.kind() == std::io::ErrorKind::NotFound {
        Error::Unsupported(format!(
            "`{what}` was not found: the `ffmpeg` program is needed to read video files: \
             install it ({FFMPEG_INSTALL}), or read a folder of frames (`FrameSource::folder`)"
        ))
    } else {
        Error::Unsupported(format!("cannot run `{what}`: {e}"))
    }
}

/// What ffprobe says of a file's container and first video stream.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// The demuxer, e.g. `mov,mp4,m4a,3gp,3g2,mj2` or `avi`.
    pub format: String,
    /// The video codec, e.g. `h264`.
    pub codec: String,
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Frames per second, where the stream says.
    pub fps: Option<f64>,
    /// Frames, where the container says.
    pub frames: Option<usize>,
}

/// Demuxers that turn anything into "video": text (`tty`) and single
/// images are not a camera's footage.
const NOT_VIDEO: [&str; 3] = ["tty", "image2", "lavfi"];

/// Probes `path`, refusing what is not a video a camera could make.
///
/// # Errors
/// [`Error::Missing`] for a path that is not there; [`Error::Data`] naming
/// the file for a folder, text, a still image, a file without a video
/// stream or with an empty one, or frames outside the size limit.
pub fn probe(path: &Path) -> Result<Probe> {
    if !path.exists() {
        return Err(Error::Missing {
            path: path.to_path_buf(),
            hint: "`FrameSource::video` reads a video file".into(),
        });
    }
    if path.is_dir() {
        return Err(Error::data(
            path,
            "is a folder: read it as a folder of frames (`FrameSource::folder`)",
        ));
    }
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-of",
            "json",
            "-show_entries",
        ])
        .arg("format=format_name:stream=codec_name,width,height,avg_frame_rate,nb_frames")
        .arg(path)
        .output()
        .map_err(|e| spawn_error("ffprobe", e))?;
    let said = String::from_utf8_lossy(&out.stderr).trim().to_string();
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
    let format = json["format"]["format_name"]
        .as_str()
        .unwrap_or("")
        .to_string();
    if !out.status.success() || format.is_empty() {
        let why = said.lines().last().unwrap_or("no container ffprobe knows");
        return Err(Error::data(
            path,
            format!("is not a video ffprobe can read: {why}"),
        ));
    }
    if NOT_VIDEO.contains(&format.as_str()) || format.ends_with("_pipe") {
        return Err(Error::data(
            path,
            format!(
                "is read by ffmpeg as `{format}` (text or a still image), not as a video: pass a \
                 video file, or a folder of frames (`FrameSource::folder`)"
            ),
        ));
    }
    let s = &json["streams"][0];
    let dim = |k: &str| s[k].as_u64().map(|v| v as usize);
    let (Some(width), Some(height)) = (dim("width"), dim("height")) else {
        return Err(Error::data(
            path,
            format!("its container (`{format}`) holds no video stream"),
        ));
    };
    super::frame::check_frame_size(width, height).map_err(|why| Error::data(path, why))?;
    let frames = s["nb_frames"].as_str().and_then(|n| n.parse().ok());
    if frames == Some(0) {
        return Err(Error::data(path, "its video stream holds no frames"));
    }
    Ok(Probe {
        format,
        codec: s["codec_name"].as_str().unwrap_or("").to_string(),
        width,
        height,
        fps: s["avg_frame_rate"].as_str().and_then(frame_rate),
        frames,
    })
}

/// ffprobe's `30000/1001` or `25/1` as frames per second.
fn frame_rate(r: &str) -> Option<f64> {
    let (n, d) = r.split_once('/').unwrap_or((r, "1"));
    let (n, d): (f64, f64) = (n.parse().ok()?, d.parse().ok()?);
    let fps = n / d;
    (fps.is_finite() && fps > 0.0).then_some(fps)
}

/// What ffmpeg wrote on stderr while decoding.
#[derive(Default)]
struct DecodeLog {
    /// Its first lines.
    first: Vec<String>,
    lines: usize,
    /// Frames decoded when the first line came.
    at_frame: Option<usize>,
}

/// A video being decoded, one frame at a time.
pub struct Video {
    path: PathBuf,
    child: Child,
    stdout: ChildStdout,
    /// What ffprobe said before decoding.
    pub probe: Probe,
    next: usize,
    decoded: Arc<AtomicUsize>,
    log: Arc<Mutex<DecodeLog>>,
    reader: Option<std::thread::JoinHandle<()>>,
    strict: bool,
    warnings: Vec<String>,
    ended: bool,
}

impl Video {
    /// Probes and starts decoding `path`; with `strict`, a damaged or
    /// short file is an error at its end instead of a warning.
    pub fn open(path: &Path, strict: bool) -> Result<Video> {
        let probe = probe(path)?;
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"]);
        let (child, stdout, stderr) = spawn_ffmpeg(&mut cmd)?;
        let decoded = Arc::new(AtomicUsize::new(0));
        let log = Arc::new(Mutex::new(DecodeLog::default()));
        let (d, l) = (decoded.clone(), log.clone());
        let reader = std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr)
                .lines()
                .map_while(|l| l.ok())
            {
                let mut log = l.lock().unwrap_or_else(|p| p.into_inner());
                log.lines += 1;
                log.at_frame.get_or_insert(d.load(Ordering::SeqCst) + 1);
                if log.first.len() < 3 {
                    log.first.push(line);
                }
            }
        });
        Ok(Video {
            path: path.to_path_buf(),
            child,
            stdout,
            probe,
            next: 0,
            decoded,
            log,
            reader: Some(reader),
            strict,
            warnings: Vec::new(),
            ended: false,
        })
    }

    /// What was wrong with the file, once it is read to its end.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The next frame, or None at the end (where the decode is checked).
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        if self.ended {
            return Ok(None);
        }
        let (w, h) = (self.probe.width, self.probe.height);
        let mut rgb = vec![0u8; w * h * 3];
        let mut got = 0;
        while got < rgb.len() {
            match self.stdout.read(&mut rgb[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) => return Err(Error::io(self.path.clone(), e)),
            }
        }
        if got < rgb.len() {
            self.ended = true;
            self.end(got)?;
            return Ok(None);
        }
        self.next += 1;
        self.decoded.store(self.next, Ordering::SeqCst);
        Ok(Some(Frame::new(self.next, w, h, rgb)))
    }

    /// At the end of the pipe: ffmpeg's status and messages, and the frames
    /// read against those announced, as warnings (errors when strict); no
    /// frame at all is an error.
    fn end(&mut self, partial: usize) -> Result<()> {
        let status = self.child.wait().map_err(|e| Error::io(&self.path, e))?;
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let log = self.log.lock().unwrap_or_else(|p| p.into_inner());
        let mut problems = Vec::new();
        if log.lines > 0 || !status.success() {
            problems.push(format!(
                "ffmpeg reported {} decode problem(s) ({status}), the first near frame {}: {}",
                log.lines,
                log.at_frame.unwrap_or(self.next + 1),
                log.first.first().map_or("(no message)", String::as_str)
            ));
        }
        if partial > 0 {
            problems.push(format!(
                "frame {} ends after {partial} bytes",
                self.next + 1
            ));
        }
        if let Some(n) = self.probe.frames.filter(|&n| self.next < n) {
            problems.push(format!(
                "{} of the {n} frames the file announces were decoded: it ends early (truncated?)",
                self.next
            ));
        }
        if self.next == 0 {
            let why = problems.join("; ");
            return Err(Error::data(
                &self.path,
                format!("no frame could be decoded. {why}"),
            ));
        }
        if self.strict && !problems.is_empty() {
            return Err(Error::data(
                &self.path,
                format!("{} (a strict source)", problems.join("; ")),
            ));
        }
        let path = self.path.display().to_string();
        self.warnings = problems
            .into_iter()
            .map(|p| format!("{path}: {p}"))
            .collect();
        Ok(())
    }
}

impl Drop for Video {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
