//! What `vitped predict` leaves in its output folder, owned by the run that
//! wrote it: an earlier run's files are refused or replaced, never mixed in;
//! the video is encoded as frames come and appears only when whole; a run
//! that fails or is interrupted leaves no empty folder and no half-written
//! video.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use super::rowfile::RowFile;
use vitped::error::{Error, Result};
use vitped::runtime::pipeline::FrameResult;
use vitped::runtime::stream::{crosses, TrackProbability};

/// The files a run writes into OUT (besides `overlay/`).
pub const RUN_FILES: [&str; 11] = [
    "predictions.csv",
    "predictions.json",
    "predictions.jsonl",
    "summary.csv",
    "summary.json",
    "detections.txt",
    "tracks.txt",
    "poses.csv",
    "context.csv",
    "context.json",
    "run.json",
];

/// The output folder of one run.
pub struct OutDir {
    pub path: PathBuf,
    made: bool,
    overlay_made: bool,
    /// `false` for `--out -`: the lines go to standard output, no file is written.
    files: bool,
}

impl OutDir {
    /// Claims `path` for this run: made when missing and tried for
    /// writing; when it holds files, refused unless `overwrite`. An earlier
    /// run's outputs are removed later, by [`OutDir::replace_earlier`],
    /// once the run's inputs are found good.
    pub fn claim(path: &Path, overwrite: bool) -> Result<Self> {
        if path.exists() && !path.is_dir() {
            return Err(Error::data(
                path,
                "is a file; --out names a folder to write into",
            ));
        }
        let entries: Vec<PathBuf> = match std::fs::read_dir(path) {
            Ok(d) => d.filter_map(|e| e.ok().map(|e| e.path())).collect(),
            Err(_) => Vec::new(),
        };
        if !entries.is_empty() && !overwrite {
            return Err(Error::data(
                path,
                format!(
                    "already holds {} entries (an earlier run's?): pass --overwrite to replace \
                     that run's outputs, or name another --out folder",
                    entries.len()
                ),
            ));
        }
        let made = !path.exists();
        std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        check_writable(path)?;
        Ok(OutDir {
            path: path.to_path_buf(),
            made,
            overlay_made: false,
            files: true,
        })
    }

    /// Removes an earlier run's outputs ([`RUN_FILES`] and `overlay/`'s
    /// frames) and leaves anything else; for `--overwrite`, once nothing
    /// is left that could refuse the run.
    pub fn replace_earlier(&self) -> Result<()> {
        match self.files {
            true => remove_earlier_run(&self.path),
            false => Ok(()),
        }
    }

    /// `--out -`: nothing is written but standard output's lines.
    pub fn stdout() -> Self {
        OutDir {
            path: PathBuf::from("-"),
            made: false,
            overlay_made: false,
            files: false,
        }
    }

    /// Whether this run writes files (not `--out -`).
    pub fn writes_files(&self) -> bool {
        self.files
    }

    /// `OUT/overlay/`, made on first use.
    pub fn overlay(&mut self) -> Result<PathBuf> {
        let dir = self.path.join("overlay");
        if !self.overlay_made {
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            self.overlay_made = true;
        }
        Ok(dir)
    }

    /// After a failure: removes `overlay/` and OUT where this run made them
    /// and they stayed empty.
    pub fn abandon(&self) {
        if !self.files {
            return;
        }
        let _ = std::fs::remove_dir(self.path.join("overlay"));
        if self.made {
            let _ = std::fs::remove_dir(&self.path);
        }
    }
}

/// Refuses a run that would write over what it reads: an output path
/// (`--video-out`, `--save-inputs`, OUT's files and `overlay/`) that is
/// one of its inputs (the frames, the video, the tracks or detections, the
/// model, the pose estimator, the detector).
pub fn check_not_inputs(a: &super::predict::PredictArgs) -> Result<()> {
    let inputs = [
        ("--frames", &a.frames),
        ("--video", &a.video),
        ("--tracks", &a.tracks),
        ("--detections", &a.detections),
        ("--weights", &a.weights),
        ("--pose-weights", &a.pose_weights),
        ("--detector", &a.detector.detector),
    ];
    let mut outputs: Vec<(String, PathBuf)> = [
        ("--video-out", &a.video_out),
        ("--save-inputs", &a.save_inputs),
    ]
    .into_iter()
    .filter_map(|(f, p)| p.clone().map(|p| (f.to_string(), p)))
    .collect();
    if a.out != Path::new("-") {
        for f in RUN_FILES.iter().chain(&["overlay"]) {
            outputs.push((format!("--out's {f}"), a.out.join(f)));
        }
    }
    for (out_flag, o) in &outputs {
        let o = resolved(o);
        for (in_flag, i) in inputs.iter().filter_map(|(f, p)| Some((f, p.as_deref()?))) {
            let name = i.to_string_lossy();
            if name != "-" && !name.contains("://") && resolved(i) == o {
                return Err(Error::data(
                    i,
                    format!(
                        "is both {in_flag} and {out_flag}: the run would write over what it \
                         reads; name another output"
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// `p` absolute with its links resolved, as far as it exists.
fn resolved(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let parent = p
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    match (parent.canonicalize(), p.file_name()) {
        (Ok(d), Some(n)) => d.join(n),
        _ => std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf()),
    }
}

/// A file made and removed in `dir`: a folder that cannot be written (read
/// only, full) is refused before any frame is read.
fn check_writable(dir: &Path) -> Result<()> {
    let probe = dir.join(format!(".vitped-write-check-{}", std::process::id()));
    let made = std::fs::File::create(&probe).and_then(|mut f| f.write_all(b"0\n"));
    let _ = std::fs::remove_file(&probe);
    made.map_err(|e| {
        Error::data(
            dir,
            format!("cannot be written ({e}): --out names a folder the run can write into"),
        )
    })
}

/// Removes [`RUN_FILES`] and `overlay/NNNNNN.png` from `dir` (and
/// `overlay/` once empty).
fn remove_earlier_run(dir: &Path) -> Result<()> {
    for f in RUN_FILES {
        let p = dir.join(f);
        if p.is_file() {
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
    }
    let overlay = dir.join("overlay");
    if let Ok(d) = std::fs::read_dir(&overlay) {
        for e in d.filter_map(|e| e.ok()) {
            let name = e.file_name().to_string_lossy().to_string();
            let ours = name
                .strip_suffix(".png")
                .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()));
            if ours {
                std::fs::remove_file(e.path()).map_err(|err| Error::io(e.path(), err))?;
            }
        }
        let _ = std::fs::remove_dir(&overlay);
    }
    Ok(())
}

/// `--video-out`: frames piped into `ffmpeg` as they are drawn, encoded to a
/// hidden file beside the target and renamed onto it when whole. An MP4 is
/// written in fragments of about a second, each playable alone, so a run
/// cut short (a full disk, a failure elsewhere) keeps a video that plays
/// up to its last whole fragment ([`VideoWriter::salvage`]). Dropped
/// otherwise, it stops `ffmpeg` and removes the hidden file.
pub struct VideoWriter {
    target: PathBuf,
    partial: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    frames: usize,
}

impl VideoWriter {
    /// Starts `ffmpeg` for `[width, height]` RGB frames at `fps`.
    pub fn start(target: &Path, size: [usize; 2], fps: f64) -> Result<Self> {
        let name = target.file_name().map(|n| n.to_string_lossy().to_string());
        let name = name.ok_or_else(|| Error::data(target, "names no file"))?;
        let partial = target.with_file_name(format!(".{name}.partial"));
        let format = target
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .filter(|e| e != "mkv")
            .unwrap_or_else(|| "matroska".into());
        let mut cmd = Command::new("ffmpeg");
        cmd.args([
            "-v", "error", "-nostdin", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
        ])
        .args(["-s", &format!("{}x{}", size[0], size[1])])
        .args(["-framerate", &fps.to_string(), "-i", "-"])
        // yuv420p needs even sides: pad odd ones by a pixel.
        .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
        // veryfast: a third of the default preset's CPU time, so the
        // encoder keeps pace with the detector on two cores (docs/DECISIONS.md).
        .args(["-c:v", "libx264", "-preset", "veryfast"])
        .args(["-pix_fmt", "yuv420p", "-f", &format]);
        if matches!(format.as_str(), "mp4" | "mov" | "m4v") {
            // A key frame a second, each starting a fragment with its own index.
            let gop = fps.round().max(1.0).to_string();
            cmd.args(["-g", &gop])
                .args(["-movflags", "+frag_keyframe+empty_moov+default_base_moof"]);
        }
        cmd.arg(&partial).stdin(Stdio::piped());
        // Its own process group: Ctrl-C reaches vitped, which stops it.
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        vitped::media::video::kill_with_parent(&mut cmd);
        let mut child = cmd.spawn().map_err(|e| {
            Error::Unsupported(format!(
                "--video-out needs the `ffmpeg` program ({}): {e}",
                vitped::media::video::FFMPEG_INSTALL
            ))
        })?;
        let stdin = child.stdin.take();
        Ok(VideoWriter {
            target: target.to_path_buf(),
            partial,
            child,
            stdin,
            frames: 0,
        })
    }

    /// Appends one frame's RGB bytes.
    pub fn push(&mut self, rgb: &[u8]) -> Result<()> {
        let stdin = self.stdin.as_mut().expect("open until finish");
        if let Err(e) = stdin.write_all(rgb) {
            let status = self.child.wait().ok();
            let status = status.map_or("?".into(), |s| s.to_string());
            let why = full(&self.partial).unwrap_or_else(|| format!("{e}; ffmpeg {status}"));
            return Err(Error::data(
                &self.target,
                format!("ffmpeg stopped taking frames: {why}"),
            ));
        }
        self.frames += 1;
        Ok(())
    }

    /// After the run failed: ends the stream, waits for `ffmpeg` and puts
    /// what it wrote in place (whole fragments play); the frames sent, or
    /// `None` where nothing was written.
    pub fn salvage(mut self) -> Option<usize> {
        drop(self.stdin.take());
        let _ = self.child.wait();
        let written = std::fs::metadata(&self.partial).is_ok_and(|m| m.len() > 0);
        (written && std::fs::rename(&self.partial, &self.target).is_ok()).then_some(self.frames)
    }

    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Ends the stream, waits for `ffmpeg` and puts the video in place;
    /// returns the frames it holds.
    pub fn finish(mut self) -> Result<usize> {
        drop(self.stdin.take());
        let status = self.child.wait().map_err(|e| Error::io(&self.target, e))?;
        if !status.success() {
            return Err(Error::data(
                &self.target,
                format!("ffmpeg could not encode the overlay frames ({status})"),
            ));
        }
        std::fs::rename(&self.partial, &self.target).map_err(|e| Error::io(&self.target, e))?;
        Ok(self.frames)
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if self.stdin.is_some() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        let _ = std::fs::remove_file(&self.partial);
    }
}

/// Why `path` could take no more, where it is for want of room: the size
/// limit (`ulimit -f`) reached, or its disk full.
fn full(path: &Path) -> Option<String> {
    let size = std::fs::metadata(path).ok()?.len();
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit and statvfs write only into the structs given.
    let limited = unsafe { libc::getrlimit(libc::RLIMIT_FSIZE, &mut limit) } == 0
        && limit.rlim_cur != libc::RLIM_INFINITY
        && size + 4096 >= limit.rlim_cur;
    if limited {
        return Some(super::rowfile::SIZE_LIMIT.into());
    }
    let dir = std::ffi::CString::new(path.parent()?.as_os_str().as_encoded_bytes()).ok()?;
    let mut fs: libc::statvfs = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::statvfs(dir.as_ptr(), &mut fs) } == 0;
    (ok && fs.f_bavail == 0).then(|| super::rowfile::DISK_FULL.into())
}

/// Checks that the `ffmpeg` program runs, before any work.
pub fn check_ffmpeg(flag: &str) -> Result<()> {
    let ok = Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        Ok(())
    } else {
        Err(Error::Unsupported(format!(
            "{flag} needs the `ffmpeg` program, which was not found ({})",
            vitped::media::video::FFMPEG_INSTALL
        )))
    }
}

/// How rows are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RowFormat {
    /// `predictions.csv` and `summary.csv`
    Csv,
    /// `predictions.json` and `summary.json` (arrays of objects)
    Json,
    /// `predictions.jsonl` (one object per frame, flushed as it is done;
    /// standard output with `--out -`) and `summary.json`
    Jsonl,
}

impl RowFormat {
    /// The predictions' file name.
    pub fn rows_file(self) -> &'static str {
        match self {
            RowFormat::Csv => "predictions.csv",
            RowFormat::Json => "predictions.json",
            RowFormat::Jsonl => "predictions.jsonl",
        }
    }

    /// The per-track summary's file name.
    pub fn summary_file(self) -> &'static str {
        match self {
            RowFormat::Csv => "summary.csv",
            RowFormat::Json | RowFormat::Jsonl => "summary.json",
        }
    }
}

/// The predictions, written row by row as frames are done
/// (`predictions.csv` or `.json`; JSON lines are written by
/// [`super::jsonl::JsonLines`]), and per track what a reader asks first,
/// written at the end. Memory holds one summary per track seen, never
/// the rows.
pub struct Rows {
    file: Option<RowFile>,
    format: RowFormat,
    /// `Some(name)`: each row names the backend it ran on (`gpu`, `cpu` after the GPU failed).
    backend_column: Option<&'static str>,
    tracks: BTreeMap<String, TrackSummary>,
    count: usize,
}

/// One track, summed up: when it was seen, when predicted on, and its
/// first frame predicted to cross (docs/STREAMING.md, "Outputs").
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSummary {
    pub track: String,
    pub first_seen_frame: usize,
    pub last_seen_frame: usize,
    /// The first frame with a probability: its window filled.
    pub first_predicted_frame: Option<usize>,
    pub last_predicted_frame: Option<usize>,
    pub predictions: usize,
    pub max_probability: Option<f32>,
    /// The first frame at which p ≥ 0.5, if any.
    pub first_crossing_frame: Option<usize>,
}

impl Rows {
    /// Rows into `dir` (none: `--out -`) in `format`, with a `backend`
    /// column where `backend_column` names the run's.
    pub fn start(
        dir: Option<&Path>,
        format: RowFormat,
        backend_column: Option<&'static str>,
    ) -> Result<Self> {
        let mut head = String::from("frame,track,probability");
        if backend_column.is_some() {
            head.push_str(",backend");
        }
        head.push('\n');
        let file = match (dir, format) {
            (Some(d), RowFormat::Csv) => Some(RowFile::create(
                &d.join(format.rows_file()),
                head.as_bytes(),
                b"",
            )?),
            (Some(d), RowFormat::Json) => Some(RowFile::create(
                &d.join(format.rows_file()),
                b"[",
                b"\n]\n",
            )?),
            _ => None,
        };
        Ok(Rows {
            file,
            format,
            backend_column,
            tracks: BTreeMap::new(),
            count: 0,
        })
    }

    /// Takes one frame: its tracks seen, its predictions written.
    pub fn add(&mut self, r: &FrameResult) -> Result<()> {
        for d in r.tracks {
            let s = self
                .tracks
                .entry(d.track.clone())
                .or_insert_with(|| TrackSummary::seen(&d.track, r.frame.index));
            s.last_seen_frame = r.frame.index;
        }
        let backend = self
            .backend_column
            .map(|b| if r.fallback { "cpu" } else { b });
        for p in r.predictions {
            if let Some(s) = self.tracks.get_mut(&p.track) {
                s.predicted(p);
            }
            self.count += 1;
            if let Some(f) = &mut self.file {
                let row = row_text(p, self.format, f.rows() == 0, backend);
                f.row(row.as_bytes());
            }
        }
        match &mut self.file {
            Some(f) => f.commit(),
            None => Ok(()),
        }
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// The tracks in natural id order.
    pub fn summaries(&self) -> Vec<&TrackSummary> {
        let mut v: Vec<&TrackSummary> = self.tracks.values().collect();
        v.sort_by(|a, b| vitped::media::frames::natural_order(&a.track, &b.track));
        v
    }

    /// Closes `predictions.*` and writes `summary.*` into `dir`; their paths.
    pub fn finish(&mut self, dir: &Path) -> Result<[PathBuf; 2]> {
        let rows = dir.join(self.format.rows_file());
        if let Some(f) = self.file.take() {
            f.finish()?;
        }
        Ok([rows, self.write_summary(dir)?])
    }

    /// Writes `summary.*` into `dir` (whole, or not at all); its path.
    pub fn write_summary(&self, dir: &Path) -> Result<PathBuf> {
        let path = dir.join(self.format.summary_file());
        let summary = match self.format {
            RowFormat::Csv => self.summary_csv()?,
            RowFormat::Json | RowFormat::Jsonl => {
                serde_json::to_vec_pretty(&self.summaries()).unwrap_or_default()
            }
        };
        vitped::io::write_atomically(&path, &summary)?;
        Ok(path)
    }

    /// After a failure: the rows written stay, closed whole.
    pub fn close_whole(&mut self) {
        if let Some(f) = self.file.take() {
            f.close_whole();
        }
    }

    fn summary_csv(&self) -> Result<Vec<u8>> {
        let mut csv = csv::Writer::from_writer(Vec::new());
        csv.write_record(SUMMARY_COLUMNS).map_err(csv_err)?;
        let opt = |v: Option<usize>| v.map(|f| f.to_string()).unwrap_or_default();
        for s in self.summaries() {
            let row = [
                s.track.clone(),
                s.first_seen_frame.to_string(),
                s.last_seen_frame.to_string(),
                opt(s.first_predicted_frame),
                opt(s.last_predicted_frame),
                s.predictions.to_string(),
                s.max_probability.map(|p| p.to_string()).unwrap_or_default(),
                opt(s.first_crossing_frame),
            ];
            csv.write_record(row).map_err(csv_err)?;
        }
        csv.into_inner()
            .map_err(|e| Error::Unsupported(format!("writing the CSV: {e}")))
    }
}

/// `summary.csv`'s header: each column says what it holds.
pub const SUMMARY_COLUMNS: [&str; 8] = [
    "track",
    "first_seen_frame",
    "last_seen_frame",
    "first_predicted_frame",
    "last_predicted_frame",
    "predictions",
    "max_probability",
    "first_crossing_frame",
];

impl TrackSummary {
    fn seen(track: &str, frame: usize) -> Self {
        TrackSummary {
            track: track.to_string(),
            first_seen_frame: frame,
            last_seen_frame: frame,
            first_predicted_frame: None,
            last_predicted_frame: None,
            predictions: 0,
            max_probability: None,
            first_crossing_frame: None,
        }
    }

    fn predicted(&mut self, p: &TrackProbability) {
        self.first_predicted_frame.get_or_insert(p.frame);
        self.last_predicted_frame = Some(p.frame);
        self.predictions += 1;
        let max = self.max_probability.unwrap_or(p.probability);
        self.max_probability = Some(max.max(p.probability));
        if crosses(p.probability) && self.first_crossing_frame.is_none() {
            self.first_crossing_frame = Some(p.frame);
        }
    }
}

/// One prediction as a CSV row or a JSON array's element (`first`: no comma before).
fn row_text(p: &TrackProbability, format: RowFormat, first: bool, backend: Option<&str>) -> String {
    match format {
        RowFormat::Json => {
            let mut o = serde_json::json!({
                "frame": p.frame,
                "track": p.track,
                "probability": p.probability,
                "crossing": crosses(p.probability),
            });
            if let Some(b) = backend {
                o["backend"] = serde_json::json!(b);
            }
            format!("{}\n  {o}", if first { "" } else { "," })
        }
        _ => {
            let mut csv = csv::WriterBuilder::new().from_writer(Vec::new());
            let mut row = vec![
                p.frame.to_string(),
                p.track.clone(),
                p.probability.to_string(),
            ];
            row.extend(backend.map(String::from));
            let _ = csv.write_record(&row);
            String::from_utf8(csv.into_inner().unwrap_or_default()).unwrap_or_default()
        }
    }
}

fn csv_err(e: csv::Error) -> Error {
    Error::Unsupported(format!("writing the CSV: {e}"))
}

/// p50, p95, p99 and the largest of `seconds`, in milliseconds (nearest
/// rank); `None` for none.
pub fn latency_ms(seconds: &[f32]) -> Option<[f64; 4]> {
    let mut v: Vec<f64> = seconds.iter().map(|s| f64::from(*s) * 1e3).collect();
    v.sort_by(f64::total_cmp);
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (!v.is_empty()).then(|| [rank(0.50), rank(0.95), rank(0.99), v[v.len() - 1]])
}
