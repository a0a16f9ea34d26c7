//! Live sources through the `ffmpeg` program: a stream URL (`udp://`,
//! `tcp://`, `rtp://`, `rtsp://`, `http://`, ...), standard input (`-`:
//! MPEG-TS, MJPEG or y4m, as ffmpeg probes it), a V4L2 camera
//! (`/dev/videoN`) or a named pipe. Nothing is probed ahead (a stream
//! cannot be read twice): the frame size comes from ffmpeg's own report of
//! its output. A reader thread takes every frame as it comes, so the camera
//! is never blocked; when the caller falls behind, the oldest waiting frames
//! are dropped and counted (`realtime`). A source that sends nothing for
//! the stall timeout ends.

use std::collections::VecDeque;
use std::io::{BufRead, Read};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use super::frame::Frame;
use super::video::spawn_ffmpeg;
use crate::error::{Error, Result};

/// How a live source is read.
#[derive(Clone, Copy, Debug)]
pub struct LiveOptions {
    /// Never block the source: when the caller falls behind, the oldest
    /// waiting frames are dropped (counted), and frames are timed as they
    /// arrive. Off: the reader waits for the caller, and frames are timed
    /// at the stream's rate (a recording sent through a pipe).
    pub realtime: bool,
    /// A source that sends no frame for this long ends.
    pub stall_timeout: Duration,
    /// Frames waiting for the caller at most.
    pub queue: usize,
}

impl Default for LiveOptions {
    /// Realtime, a 5 s stall timeout, 2 frames waiting at most.
    fn default() -> Self {
        LiveOptions {
            realtime: true,
            stall_timeout: Duration::from_secs(5),
            queue: 2,
        }
    }
}

/// Whether `name` names a live source rather than a file: a URL, `-`, a
/// character device (a camera) or a named pipe.
pub fn is_live(name: &str) -> bool {
    if name == "-" || (name.contains("://") && !name.starts_with("file://")) {
        return true;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if let Ok(m) = std::fs::metadata(name) {
            let t = m.file_type();
            return t.is_fifo() || t.is_char_device();
        }
    }
    false
}

/// The frames waiting for the caller, and how the reader ended.
#[derive(Default)]
struct Queue {
    frames: VecDeque<Frame>,
    /// Frames read from the source so far.
    read: usize,
    /// Frames dropped because the caller was behind.
    dropped: usize,
    /// Frames the reader may keep beyond the queue's size: `None` until the
    /// caller takes its first frame (it plans its stages first), up to
    /// [`STARTUP_BACKLOG`] then; after, what was waiting at that first
    /// take, one less at every take: the start's frames are worked off,
    /// never added to.
    allowance: Option<usize>,
    /// The reader's end: `Some(None)` at the source's end, `Some(Some(why))`
    /// on an error.
    ended: Option<Option<String>>,
    /// ffmpeg's warnings and errors after the first frame, each naming the
    /// frame it came at (the first [`WARNINGS_KEPT`]), and how many more.
    warnings: Vec<String>,
    more_warnings: usize,
}

/// Warnings kept whole; the rest are counted.
const WARNINGS_KEPT: usize = 20;

type Shared = Arc<(Mutex<Queue>, Condvar)>;

/// What ffmpeg reports before the first frame.
struct Header {
    width: usize,
    height: usize,
    fps: Option<f64>,
}

/// A live source being read ([`Live::open`]).
pub struct Live {
    name: String,
    child: Child,
    shared: Shared,
    opts: LiveOptions,
    /// Frames per second, where the stream says.
    pub fps: Option<f64>,
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// ffmpeg's last messages.
    said: Arc<Mutex<VecDeque<String>>>,
    last_frame: Instant,
    stalled: bool,
    cancel: Option<Box<dyn Fn() -> bool + Send>>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

/// Frames kept for a caller that has not taken its first one yet (it plans
/// its stages once the frame size is known): a start without drops where
/// the caller then keeps up, its first frames late instead, as the latency
/// figures show.
pub const STARTUP_BACKLOG: usize = 32;

/// Waits up to this much longer than the stall timeout for the first
/// frame: ffmpeg probes a stream before it decodes it.
const PROBE_GRACE: Duration = Duration::from_secs(10);

impl Live {
    /// Starts ffmpeg on `name` (see [`is_live`]; a file is read at its own
    /// rate, as a camera would send it) and waits for its first frame.
    ///
    /// # Errors
    /// No `ffmpeg`; a source ffmpeg cannot open (its message); nothing
    /// within the stall timeout (and the probe's grace); frames outside the
    /// size limit.
    pub fn open(name: &str, opts: LiveOptions) -> Result<Live> {
        if opts.queue == 0 {
            return Err(Error::field("LiveOptions::queue", "must be at least 1"));
        }
        let mut cmd = Command::new("ffmpeg");
        // Each line tagged with its level; `verbose` for the filter graph's
        // input size, which says when a stream changes its frame size.
        cmd.args(["-hide_banner", "-nostats", "-loglevel", "level+verbose"]);
        // No probing beyond the codec's parameters: frames probed are
        // handed over in one burst, which a realtime queue would drop.
        cmd.args(["-probesize", "32", "-analyzeduration", "0"]);
        // A decoder that holds no frame back for reordering it does not need.
        cmd.args(["-flags", "low_delay"]);
        if name == "-" {
            cmd.args(["-i", "pipe:0"]).stdin(Stdio::inherit());
        } else {
            cmd.arg("-nostdin").stdin(Stdio::null());
            if name.starts_with("/dev/video") {
                cmd.args(["-f", "v4l2"]);
            } else if !is_live(name) {
                cmd.arg("-re");
            }
            cmd.args(["-i", name]);
        }
        // Each decoded frame once: a stream whose timestamps jump (a
        // corrupt packet) must not be filled with copies of a frame.
        cmd.args(["-map", "0:v:0", "-fps_mode", "passthrough"]);
        cmd.args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"]);
        let (child, stdout, stderr) = spawn_ffmpeg(&mut cmd)?;
        let said = Arc::new(Mutex::new(VecDeque::new()));
        let shared: Shared = Arc::new((Mutex::new(Queue::default()), Condvar::new()));
        let (to_open, header) = mpsc::channel();
        let log = std::thread::spawn({
            let (said, shared) = (said.clone(), shared.clone());
            move || read_log(stderr, to_open, said, shared)
        });
        let mut live = Live {
            name: name.to_string(),
            child,
            shared,
            opts,
            fps: None,
            width: 0,
            height: 0,
            said,
            last_frame: Instant::now(),
            stalled: false,
            cancel: None,
            threads: vec![log],
        };
        let h = live.header(header)?;
        (live.width, live.height, live.fps) = (h.width, h.height, h.fps);
        let shared = live.shared.clone();
        let frame = (h.width, h.height);
        live.threads.push(std::thread::spawn(move || {
            read_frames(stdout, frame, opts, shared)
        }));
        Ok(live)
    }

    /// ffmpeg's report of its output, or why it gave none.
    fn header(&mut self, header: mpsc::Receiver<Header>) -> Result<Header> {
        let wait = self.opts.stall_timeout + PROBE_GRACE;
        match header.recv_timeout(wait) {
            Ok(h) => {
                super::frame::check_frame_size(h.width, h.height)
                    .map_err(|why| Error::data(&self.name, why))?;
                Ok(h)
            }
            Err(mpsc::RecvTimeoutError::Timeout) => Err(Error::data(
                &self.name,
                format!(
                    "sent no frame within {:.0} s (the stall timeout and {} s for ffmpeg to probe \
                     the stream)",
                    wait.as_secs_f64(),
                    PROBE_GRACE.as_secs()
                ),
            )),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let _ = self.child.wait();
                Err(Error::data(
                    &self.name,
                    format!("ffmpeg could not read it: {}", self.last_said()),
                ))
            }
        }
    }

    fn last_said(&self) -> String {
        let said = self.said.lock().unwrap_or_else(|p| p.into_inner());
        said.back()
            .cloned()
            .unwrap_or_else(|| "(no message)".into())
    }

    /// Asked every tenth of a second while waiting for a frame: `true` ends
    /// the source (e.g. on Ctrl-C).
    pub fn set_cancel(&mut self, cancel: Box<dyn Fn() -> bool + Send>) {
        self.cancel = Some(cancel);
    }

    /// Frames dropped so far: because the caller was behind, or left
    /// waiting when it was cancelled.
    pub fn dropped(&self) -> usize {
        self.lock().dropped
    }

    /// Frames taken from the source so far, dropped ones included.
    pub fn read(&self) -> usize {
        self.lock().read
    }

    /// ffmpeg's warnings after the first frame (a corrupt packet, a frame
    /// size that changed), each naming the frame it came at.
    pub fn warnings(&self) -> Vec<String> {
        let q = self.lock();
        let mut w: Vec<String> = q
            .warnings
            .iter()
            .map(|m| format!("{}: {m}", self.name))
            .collect();
        if q.more_warnings > 0 {
            w.push(format!(
                "{}: {} more warnings from ffmpeg",
                self.name, q.more_warnings
            ));
        }
        w
    }

    /// Whether the source ended by sending nothing for the stall timeout.
    pub fn stalled(&self) -> bool {
        self.stalled
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Queue> {
        self.shared.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The oldest waiting frame; `None` at the source's end, when it
    /// stalled, or when cancelled.
    ///
    /// # Errors
    /// The reader's: a frame cut short, a read error.
    pub fn next_frame(&mut self) -> Result<Option<Frame>> {
        let (lock, ready) = &*self.shared;
        let mut q = lock.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            // Asked first: a camera that keeps the queue full must not
            // outlast a stop.
            if self.cancel.as_ref().is_some_and(|c| c()) {
                // The frames waiting are dropped, and the reader takes no more.
                q.dropped += q.frames.len();
                q.frames.clear();
                q.ended.get_or_insert(None);
                ready.notify_all();
                return Ok(None);
            }
            if let Some(mut f) = q.frames.pop_front() {
                if let (false, Some(r)) = (self.opts.realtime, self.fps) {
                    f.time = Some((f.index - 1) as f64 / r);
                }
                let left = q.frames.len();
                let a = q.allowance.get_or_insert(left + 1);
                *a = a.saturating_sub(1).min(left);
                ready.notify_all();
                self.last_frame = Instant::now();
                return Ok(Some(f));
            }
            match &q.ended {
                Some(None) => return Ok(None),
                Some(Some(why)) => return Err(Error::data(&self.name, why.clone())),
                None => {}
            }
            if self.last_frame.elapsed() >= self.opts.stall_timeout {
                self.stalled = true;
                return Ok(None);
            }
            let tick = Duration::from_millis(100);
            q = ready
                .wait_timeout(q, tick)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// The source's name, as opened.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // The reader may wait for room in the queue: let it see the end.
        self.lock().ended.get_or_insert(None);
        self.shared.1.notify_all();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Reads ffmpeg's messages: the output's size (and the input's rate) is
/// sent once, the last few lines kept; after the first frame its warnings
/// and errors, and a change of the frame size, go to the queue.
fn read_log(
    stderr: std::process::ChildStderr,
    to_open: mpsc::Sender<Header>,
    said: Arc<Mutex<VecDeque<String>>>,
    shared: Shared,
) {
    let (mut fps, mut output, mut sent) = (None, false, false);
    let mut first_size = None;
    for line in std::io::BufReader::new(stderr)
        .lines()
        .map_while(|l| l.ok())
    {
        let (level, text) = leveled(&line);
        output |= text.starts_with("Output #0");
        if text.contains("Video:") && !sent {
            // The input's rate where it says one, else the output's (ffmpeg's guess).
            fps = fps.or_else(|| rate_in(text));
            if let (true, Some((width, height))) = (output, size_in(text)) {
                let _ = to_open.send(Header { width, height, fps });
                sent = true;
            }
        }
        if let Some(size) = graph_input_size(&line) {
            match first_size {
                None => first_size = Some(size),
                Some(first) if first != size => resized(&shared, first, size),
                Some(_) => {}
            }
        } else if sent && matches!(level, "warning" | "error" | "fatal") {
            warn(&shared, text);
        }
        if level == "verbose" {
            continue;
        }
        let mut s = said.lock().unwrap_or_else(|p| p.into_inner());
        s.push_back(text.to_string());
        if s.len() > 8 {
            s.pop_front();
        }
    }
}

/// A line of `-loglevel level+…` as its level and its text, the tags
/// (`[mpegts @ 0x…] [error] `) taken off.
fn leveled(line: &str) -> (&str, &str) {
    for level in ["fatal", "error", "warning", "info", "verbose"] {
        let tag = format!("[{level}] ");
        if let Some(at) = line.find(&tag) {
            return (level, &line[at + tag.len()..]);
        }
    }
    ("info", line)
}

/// The `w:W h:H` of a filter graph's input line: the size ffmpeg decodes.
fn graph_input_size(line: &str) -> Option<(usize, usize)> {
    if !line.contains("graph 0 input from stream") {
        return None;
    }
    let field = |k: &str| {
        line.split_whitespace()
            .find_map(|w| w.strip_prefix(k))
            .and_then(|v| v.parse().ok())
    };
    Some((field("w:")?, field("h:")?))
}

/// One of ffmpeg's warnings, named by the frame it came at.
fn warn(shared: &Shared, text: &str) {
    let at = shared.0.lock().unwrap_or_else(|p| p.into_inner()).read + 1;
    warn_raw(shared, format!("near frame {at}: ffmpeg: {text}"));
}

/// A warning kept, or counted past the first [`WARNINGS_KEPT`].
fn warn_raw(shared: &Shared, msg: String) {
    let mut q = shared.0.lock().unwrap_or_else(|p| p.into_inner());
    if q.warnings.len() < WARNINGS_KEPT {
        q.warnings.push(msg);
    } else {
        q.more_warnings += 1;
    }
}

/// The stream's frame size changed from `from` to `to`: ffmpeg scales its
/// frames to the first size, which keeps the tracks' pixels where the
/// shape is the same (a camera's lower bitrate); another shape is another
/// picture, and the stream ends there (docs/DECISIONS.md).
fn resized(shared: &Shared, from: (usize, usize), to: (usize, usize)) {
    let ratio = |(w, h): (usize, usize)| w as f64 / h.max(1) as f64;
    let mut q = shared.0.lock().unwrap_or_else(|p| p.into_inner());
    let at = q.read + 1;
    let sizes = format!("{}x{} to {}x{}", from.0, from.1, to.0, to.1);
    if (ratio(from) / ratio(to) - 1.0).abs() < 0.01 {
        drop(q);
        warn_raw(
            shared,
            format!(
                "near frame {at}: the stream changed its frame size from {sizes}, the same \
                 shape: its frames are scaled to {}x{}, the run's size",
                from.0, from.1
            ),
        );
    } else {
        q.ended.get_or_insert(Some(format!(
            "the stream changed its frame size from {sizes} near frame {at}, another shape: a \
             run keeps one frame size (its detector's plan, its tracks' pixels); start a new run \
             on the new stream"
        )));
        shared.1.notify_all();
    }
}

/// The `WxH` of an ffmpeg stream line (`..., rgb24(pc), 768x576 [SAR ...`).
fn size_in(line: &str) -> Option<(usize, usize)> {
    line.split([',', ' '])
        .filter_map(|w| w.split_once('x'))
        .filter(|(a, _)| !a.starts_with('0'))
        .find_map(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?)))
        .filter(|&(a, b): &(usize, usize)| a > 0 && b > 0)
}

/// The `N fps` of an ffmpeg stream line.
fn rate_in(line: &str) -> Option<f64> {
    let words: Vec<&str> = line.split([',', ' ']).filter(|w| !w.is_empty()).collect();
    words
        .windows(2)
        .find(|w| w[1] == "fps")
        .and_then(|w| w[0].parse().ok())
        .filter(|f: &f64| f.is_finite() && *f > 0.0)
}

/// The reader thread: every frame from ffmpeg into the queue, timed as it
/// arrives ([`Live::next_frame`] times it at the stream's rate instead
/// where it is not realtime).
fn read_frames(mut stdout: ChildStdout, (w, h): (usize, usize), opts: LiveOptions, shared: Shared) {
    let (lock, ready) = &*shared;
    let mut first = None;
    let end = loop {
        let mut rgb = vec![0u8; w * h * 3];
        match read_whole(&mut stdout, &mut rgb) {
            Ok(0) => break None,
            Ok(n) if n < rgb.len() => {
                break Some(format!(
                    "the stream ended inside a frame ({n} of {} bytes)",
                    rgb.len()
                ))
            }
            Ok(_) => {}
            Err(e) => break Some(format!("reading ffmpeg's frames: {e}")),
        }
        let arrived = Instant::now();
        let mut q = lock.lock().unwrap_or_else(|p| p.into_inner());
        if q.ended.is_some() {
            return;
        }
        q.read += 1;
        let mut f = Frame::new(q.read, w, h, rgb);
        let t0 = *first.get_or_insert(arrived);
        // Timed at the stream's rate instead when taken (`--no-realtime`).
        f.time = Some(arrived.duration_since(t0).as_secs_f64());
        f.arrived = Some(arrived);
        let room = opts.queue.max(q.allowance.unwrap_or(STARTUP_BACKLOG));
        while q.frames.len() >= room && q.ended.is_none() {
            if opts.realtime {
                q.frames.pop_front();
                q.dropped += 1;
            } else {
                q = ready.wait(q).unwrap_or_else(|p| p.into_inner());
            }
        }
        if q.ended.is_some() {
            return;
        }
        q.frames.push_back(f);
        ready.notify_all();
    };
    let mut q = lock.lock().unwrap_or_else(|p| p.into_inner());
    q.ended.get_or_insert(end);
    ready.notify_all();
}

/// Reads until `buf` is full or the stream ends: the bytes read.
fn read_whole(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    #[test]
    fn ffmpeg_stream_lines_give_size_and_rate() {
        let out = "  Stream #0:0: Video: rawvideo (RGB[24] / 0x18424752), rgb24(pc, gbr/unknown/unknown, \
                   progressive), 768x576 [SAR 1:1 DAR 4:3], q=2-31, 106168 kb/s, 10 fps, 10 tbn";
        assert_eq!(super::size_in(out), Some((768, 576)));
        let inp =
            "  Stream #0:0[0x100]: Video: mpeg2video (Main), yuv420p(tv, progressive), 768x576 \
                   [SAR 1:1 DAR 4:3], 29.97 fps, 29.97 tbr, 90k tbn";
        assert_eq!(super::rate_in(inp), Some(29.97));
        assert_eq!(super::size_in("Video: h264 0x31637661"), None);
        assert!(super::is_live("udp://127.0.0.1:23000") && super::is_live("-"));
        assert!(!super::is_live("tests/fixtures") && !super::is_live("file:///x.mp4"));
    }
}
