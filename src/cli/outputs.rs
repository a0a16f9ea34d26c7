//! What `vitped predict` leaves in its output folder, owned by the run that
//! wrote it: an earlier run's files are refused or replaced, never mixed in;
//! the video is encoded as frames come and appears only when whole; a run
//! that fails or is interrupted leaves no empty folder and no half-written
//! video.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use vitped::error::{Error, Result};
use vitped::runtime::stream::{crosses, TrackProbability};

/// The files a run writes into OUT (besides `overlay/`).
pub const RUN_FILES: [&str; 9] = [
    "predictions.csv",
    "predictions.json",
    "predictions.jsonl",
    "summary.csv",
    "summary.json",
    "detections.txt",
    "tracks.txt",
    "poses.csv",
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
    /// Claims `path` for this run: made when missing; when it holds files,
    /// refused unless `overwrite`, which removes an earlier run's outputs
    /// ([`RUN_FILES`] and `overlay/`'s frames) and leaves anything else.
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
        if overwrite {
            remove_earlier_run(path)?;
        }
        let made = !path.exists();
        std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        Ok(OutDir {
            path: path.to_path_buf(),
            made,
            overlay_made: false,
            files: true,
        })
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
/// hidden file beside the target and renamed onto it when whole. Dropped
/// before [`VideoWriter::finish`] (an error, Ctrl-C), it stops `ffmpeg` and
/// removes the hidden file.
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
        .args(["-pix_fmt", "yuv420p", "-f", &format])
        .arg(&partial)
        .stdin(Stdio::piped());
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
        stdin
            .write_all(rgb)
            .map_err(|e| Error::data(&self.target, format!("ffmpeg stopped taking frames: {e}")))?;
        self.frames += 1;
        Ok(())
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

/// Every prediction, and per track what a reader asks first: when it is
/// first predicted to cross.
#[derive(Default)]
pub struct Rows {
    rows: Vec<TrackProbability>,
    tracks: BTreeMap<String, TrackSummary>,
}

/// One track's predictions, summed up.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrackSummary {
    pub track: String,
    pub first_frame: usize,
    pub last_frame: usize,
    pub predictions: usize,
    pub max_probability: f32,
    /// The first frame at which p ≥ 0.5, if any.
    pub first_crossing_frame: Option<usize>,
}

impl Rows {
    pub fn add(&mut self, predictions: &[TrackProbability]) {
        for p in predictions {
            let s = self.tracks.entry(p.track.clone()).or_insert(TrackSummary {
                track: p.track.clone(),
                first_frame: p.frame,
                last_frame: p.frame,
                predictions: 0,
                max_probability: p.probability,
                first_crossing_frame: None,
            });
            s.last_frame = p.frame;
            s.predictions += 1;
            s.max_probability = s.max_probability.max(p.probability);
            if crosses(p.probability) && s.first_crossing_frame.is_none() {
                s.first_crossing_frame = Some(p.frame);
            }
        }
        self.rows.extend_from_slice(predictions);
    }

    pub fn count(&self) -> usize {
        self.rows.len()
    }

    /// The tracks in natural id order.
    pub fn summaries(&self) -> Vec<&TrackSummary> {
        let mut v: Vec<&TrackSummary> = self.tracks.values().collect();
        v.sort_by(|a, b| vitped::media::frames::natural_order(&a.track, &b.track));
        v
    }

    /// Writes `predictions.*` and `summary.*` into `dir`; their paths. The
    /// JSON lines were written as the frames came: only the summary is.
    pub fn write(&self, dir: &Path, format: RowFormat) -> Result<[PathBuf; 2]> {
        let paths = [
            dir.join(format.rows_file()),
            dir.join(format.summary_file()),
        ];
        let (rows, summary) = match format {
            RowFormat::Csv => (Some(self.rows_csv()?), self.summary_csv()?),
            RowFormat::Json => (Some(self.rows_json()), self.summary_json()),
            RowFormat::Jsonl => (None, self.summary_json()),
        };
        if let Some(rows) = rows {
            vitped::io::write_atomically(&paths[0], &rows)?;
        }
        vitped::io::write_atomically(&paths[1], &summary)?;
        Ok(paths)
    }

    fn rows_csv(&self) -> Result<Vec<u8>> {
        let mut csv = csv::Writer::from_writer(Vec::new());
        csv.write_record(["frame", "track", "probability"])
            .map_err(csv_err)?;
        for p in &self.rows {
            let row = [
                p.frame.to_string(),
                p.track.clone(),
                p.probability.to_string(),
            ];
            csv.write_record(row).map_err(csv_err)?;
        }
        csv.into_inner()
            .map_err(|e| Error::Unsupported(format!("writing the CSV: {e}")))
    }

    fn rows_json(&self) -> Vec<u8> {
        let rows: Vec<serde_json::Value> = self
            .rows
            .iter()
            .map(|p| {
                serde_json::json!({
                    "frame": p.frame,
                    "track": p.track,
                    "probability": p.probability,
                    "crossing": crosses(p.probability),
                })
            })
            .collect();
        serde_json::to_vec_pretty(&rows).unwrap_or_default()
    }

    fn summary_csv(&self) -> Result<Vec<u8>> {
        let mut csv = csv::Writer::from_writer(Vec::new());
        csv.write_record([
            "track",
            "first_frame",
            "last_frame",
            "predictions",
            "max_probability",
            "first_crossing_frame",
        ])
        .map_err(csv_err)?;
        for s in self.summaries() {
            let crossing = s
                .first_crossing_frame
                .map(|f| f.to_string())
                .unwrap_or_default();
            let row = [
                s.track.clone(),
                s.first_frame.to_string(),
                s.last_frame.to_string(),
                s.predictions.to_string(),
                s.max_probability.to_string(),
                crossing,
            ];
            csv.write_record(row).map_err(csv_err)?;
        }
        csv.into_inner()
            .map_err(|e| Error::Unsupported(format!("writing the CSV: {e}")))
    }

    fn summary_json(&self) -> Vec<u8> {
        serde_json::to_vec_pretty(&self.summaries()).unwrap_or_default()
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
