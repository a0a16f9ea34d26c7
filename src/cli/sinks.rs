//! Where `vitped predict` puts each frame's results as the pipeline hands
//! them over: the rows, the poses, the detector's boxes and tracks, the
//! overlay frames, the JSON lines and the progress line. Every file of
//! rows is written frame by frame ([`RowFile`]): memory holds no row past
//! its frame, and a run that stops anywhere leaves whole rows.

use std::path::{Path, PathBuf};

use super::context::ContextRows;
use super::jsonl::JsonLines;
use super::outputs::{OutDir, RowFormat, Rows, VideoWriter};
use super::overlays::{OverlayWriter, Targets};
use super::predict::PredictArgs;
use super::rowfile::RowFile;
use vitped::error::Result;
use vitped::perception::tracks::{Detection, Tracks};
use vitped::runtime::pipeline::FrameResult;

/// Frames of tracks kept to say why no prediction was made, at most.
const EARLY_FRAMES: usize = 100_000;

/// Every frame's outputs, written as the run goes.
pub struct Sinks {
    pub rows: Rows,
    pub poses: Option<PoseRows>,
    /// `context.csv` (or `.json`), where the pipeline sees orientation or
    /// the scene.
    context: Option<ContextRows>,
    /// `detections.txt` and `tracks.txt`, where the detector runs.
    mot: Option<[MotRows; 2]>,
    overlays: Option<OverlayWriter>,
    lines: Option<JsonLines>,
    bar: indicatif::ProgressBar,
    /// Frames handed over so far.
    pub taken: usize,
    /// The last frame's number.
    pub last: usize,
    /// The tracks seen while no prediction has been made (to say why
    /// none was), dropped at the first.
    pub early: Option<Tracks>,
    /// The video writer of an overlay writer that ended on an error.
    video_left: Option<VideoWriter>,
}

/// What [`Sinks::start`] is told beyond the arguments.
pub struct Wants {
    /// The pose estimator runs: `poses.csv`.
    pub poses: bool,
    /// The detector finds the tracks: `detections.txt` and `tracks.txt`.
    pub detecting: bool,
    /// The pipeline computes orientation or the scene: `context.csv`.
    pub context: bool,
    pub video: Option<VideoWriter>,
    /// Frames, where the source knows.
    pub total: Option<usize>,
    /// Each row names its backend (`--on-device-loss cpu` on a GPU).
    pub backend_column: Option<&'static str>,
}

impl Sinks {
    /// The outputs `a` asks for, into `out`, each file made (with its
    /// header) before the first frame.
    pub fn start(a: &PredictArgs, out: &mut OutDir, w: Wants) -> Result<Self> {
        let files = out.writes_files().then(|| out.path.clone());
        let dir = files.as_deref();
        let pngs = (!a.no_overlay && dir.is_some())
            .then(|| out.overlay())
            .transpose()?;
        let lines = match (a.format, dir) {
            (RowFormat::Jsonl, Some(d)) => {
                Some(JsonLines::to_file(&d.join(RowFormat::Jsonl.rows_file()))?)
            }
            (RowFormat::Jsonl, None) => Some(JsonLines::Stdout),
            _ => None,
        };
        let poses = match (w.poses, dir) {
            (true, Some(d)) => Some(PoseRows::create(d)?),
            _ => None,
        };
        let context = match (w.context && a.format != RowFormat::Jsonl, dir) {
            (true, Some(d)) => Some(ContextRows::create(d, a.format)?),
            _ => None,
        };
        let mot = match (w.detecting, dir) {
            (true, Some(d)) => Some([
                MotRows::create(&d.join("detections.txt"), false)?,
                MotRows::create(&d.join("tracks.txt"), true)?,
            ]),
            _ => None,
        };
        Ok(Sinks {
            rows: Rows::start(dir, a.format, w.backend_column)?,
            poses,
            context,
            mot,
            overlays: OverlayWriter::start(Targets {
                pngs,
                video: w.video,
            })?,
            lines,
            bar: progress(w.total),
            taken: 0,
            last: 0,
            early: Some(Tracks::default()),
            video_left: None,
        })
    }

    /// Takes one frame's results.
    pub fn take(&mut self, r: &FrameResult) -> Result<()> {
        self.taken += 1;
        self.last = r.frame.index;
        self.rows.add(r)?;
        self.keep_early(r);
        if let Some(p) = &mut self.poses {
            p.add(r.frame.index, r.tracks, r.poses)?;
        }
        if let Some(c) = &mut self.context {
            c.add(r)?;
        }
        if let Some([d, t]) = &mut self.mot {
            d.add(r.frame.index, r.detections)?;
            t.add(r.frame.index, r.tracks)?;
        }
        if let Some(w) = &mut self.overlays {
            w.push(r)?;
        }
        if let Some(l) = &mut self.lines {
            l.frame(r)?;
        }
        self.show(r);
        Ok(())
    }

    fn keep_early(&mut self, r: &FrameResult) {
        if self.rows.count() > 0 {
            self.early = None;
        }
        if let Some(t) = self
            .early
            .as_mut()
            .filter(|t| t.frames.len() < EARLY_FRAMES)
        {
            if !r.tracks.is_empty() {
                t.frames.insert(r.frame.index, r.tracks.to_vec());
            }
        }
    }

    fn show(&mut self, r: &FrameResult) {
        self.bar.set_position(r.frame.index as u64);
        let latency = r.frame.arrived.map_or(String::new(), |t| {
            format!(", latency {:.0} ms", t.elapsed().as_secs_f64() * 1e3)
        });
        let dropped = r.frame.index.saturating_sub(self.taken);
        let dropped = (dropped > 0).then(|| format!(", {dropped} dropped"));
        self.bar.set_message(format!(
            "{} tracks, {} predictions{latency}{}",
            r.tracks.len(),
            self.rows.count(),
            dropped.unwrap_or_default()
        ));
    }

    /// Waits for the overlay writer and clears the progress line; the
    /// video writer, for [`VideoWriter::finish`].
    pub fn finish_frames(&mut self) -> Result<Option<VideoWriter>> {
        self.bar.finish_and_clear();
        let Some(w) = self.overlays.take() else {
            return Ok(None);
        };
        let (ended, video) = w.finish();
        if ended.is_err() {
            self.video_left = video;
            return ended.map(|()| None);
        }
        Ok(video)
    }

    /// The boxes in `detections.txt` and `tracks.txt`, where written.
    pub fn mot_counts(&self) -> Option<(usize, usize)> {
        self.mot
            .as_ref()
            .map(|[d, t]| (d.file.rows(), t.file.rows()))
    }

    /// Closes every file of rows and writes the summary into `dir`: the
    /// rows' and the summary's paths, and the poses'.
    pub fn finish_files(&mut self, dir: &Path) -> Result<([PathBuf; 2], Option<PathBuf>)> {
        let files = self.rows.finish(dir)?;
        let poses = self.poses.take().map(PoseRows::finish).transpose()?;
        if let Some(c) = self.context.take() {
            let rows = c.rows();
            let path = c.finish()?;
            eprintln!(
                "what the camera told the model ({rows} boxes: orientation and its cue, scene): {}",
                path.display()
            );
        }
        for m in self.mot.take().into_iter().flatten() {
            m.file.finish()?;
        }
        if let Some(l) = self.lines.take() {
            l.finish()?;
        }
        Ok((files, poses))
    }

    /// A video writer to keep with [`Sinks::salvage`] (a run that failed
    /// after its overlay writer had ended well).
    pub fn keep_video(&mut self, video: Option<VideoWriter>) {
        if video.is_some() {
            self.video_left = video;
        }
    }

    /// After a failure: every file keeps its whole rows, closed, and a
    /// video keeps its whole fragments (its path and frames, where kept).
    pub fn salvage(&mut self) -> Option<(PathBuf, usize)> {
        self.bar.finish_and_clear();
        self.rows.close_whole();
        if let Some(p) = self.poses.take() {
            p.file.close_whole();
        }
        if let Some(c) = self.context.take() {
            c.close_whole();
        }
        for m in self.mot.take().into_iter().flatten() {
            m.file.close_whole();
        }
        if let Some(JsonLines::File(f)) = self.lines.take() {
            f.close_whole();
        }
        let video = match self.overlays.take() {
            Some(w) => w.salvage(),
            None => self.video_left.take(),
        }?;
        let target = video.target().to_path_buf();
        video.salvage().map(|n| (target, n))
    }
}

/// A bar with the total and the time left where the frame count is known,
/// a spinner with the rate otherwise (a live source: no end to count to).
/// Shown on a terminal only.
fn progress(total: Option<usize>) -> indicatif::ProgressBar {
    match total {
        Some(n) => indicatif::ProgressBar::new(n as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} frame {pos}/{len}, {msg} ({per_sec}, {eta} left)",
            )
            .expect("static template"),
        ),
        None => indicatif::ProgressBar::new_spinner().with_style(
            indicatif::ProgressStyle::with_template("{spinner} frame {pos}, {msg} ({per_sec})")
                .expect("static template"),
        ),
    }
}

/// `poses.csv`: one row per joint of every tracked pedestrian in every
/// frame the estimator ran on, frames numbered as in `predictions.csv`.
pub struct PoseRows {
    file: RowFile,
    people: usize,
}

impl PoseRows {
    fn create(dir: &Path) -> Result<Self> {
        let head = b"frame,track,joint,x,y,score\n";
        Ok(PoseRows {
            file: RowFile::create(&dir.join("poses.csv"), head, b"")?,
            people: 0,
        })
    }

    fn add(
        &mut self,
        frame: usize,
        tracks: &[Detection],
        poses: &[vitped::perception::pose::Pose],
    ) -> Result<()> {
        for (d, p) in tracks.iter().zip(poses) {
            self.people += 1;
            for (name, k) in vitped::perception::pose::KEYPOINTS.iter().zip(p) {
                let row = format!(
                    "{frame},{},{name},{:.2},{:.2},{:.4}\n",
                    csv_field(&d.track),
                    k.x,
                    k.y,
                    k.score
                );
                self.file.row(row.as_bytes());
            }
        }
        self.file.commit()
    }

    /// Closes `poses.csv`; its path.
    fn finish(self) -> Result<PathBuf> {
        let people = self.people;
        let path = self.file.finish()?;
        eprintln!(
            "estimated {people} poses (17 keypoints each): {}",
            path.display()
        );
        Ok(path)
    }
}

/// A track id as a CSV field: quoted where it holds a comma or a quote.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `detections.txt` (ids -1) or `tracks.txt`: MOTChallenge rows, frame by frame.
struct MotRows {
    file: RowFile,
    ids: bool,
}

impl MotRows {
    fn create(path: &Path, ids: bool) -> Result<Self> {
        Ok(MotRows {
            file: RowFile::create(path, b"", b"")?,
            ids,
        })
    }

    fn add(&mut self, frame: usize, boxes: &[Detection]) -> Result<()> {
        for b in boxes {
            let row = vitped::perception::tracks::mot_row(frame, b, self.ids);
            self.file.row(row.as_bytes());
        }
        self.file.commit()
    }
}
