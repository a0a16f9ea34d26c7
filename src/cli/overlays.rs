//! Overlay frames drawn, encoded as PNG and piped to `--video-out` on a
//! thread of their own: the pipeline hands each frame over and goes on to
//! detect in the next ones, so encoding overlaps detection instead of
//! following it. A bounded queue keeps memory flat: when the writer falls
//! behind, the pipeline waits (the wait is the `output` stage's share).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;

use super::outputs::VideoWriter;
use vitped::error::{Error, Result};
use vitped::media::frame::Frame;
use vitped::media::overlay;
use vitped::perception::orientation::Orientation;
use vitped::perception::pose::Pose;
use vitped::perception::tracks::Detection;
use vitped::runtime::pipeline::FrameResult;

/// Frames queued for the writer at most (each one frame's RGB and boxes).
const QUEUED: usize = 4;

/// What the writer draws one frame from, owned so it can cross threads.
struct Job {
    frame: Frame,
    tracks: Vec<Detection>,
    poses: Vec<Pose>,
    facing: Vec<Option<Orientation>>,
    probs: BTreeMap<String, f32>,
}

/// Where overlays go: PNG files in a folder, a video, or both.
pub struct Targets {
    /// `OUT/overlay/`, unless `--no-overlay`.
    pub pngs: Option<PathBuf>,
    /// `--video-out`.
    pub video: Option<VideoWriter>,
}

/// The writer thread and the queue to it.
pub struct OverlayWriter {
    queue: Option<SyncSender<Job>>,
    worker: Option<JoinHandle<Ended>>,
    /// The video writer of a writer that ended on an error.
    video: Option<VideoWriter>,
}

/// How the writer thread ended, and its video writer.
type Ended = (Result<()>, Option<VideoWriter>);

impl OverlayWriter {
    /// Starts the thread; None where there is nothing to write.
    ///
    /// # Errors
    /// When the thread cannot be started.
    pub fn start(targets: Targets) -> Result<Option<Self>> {
        if targets.pngs.is_none() && targets.video.is_none() {
            return Ok(None);
        }
        let (queue, jobs) = sync_channel::<Job>(QUEUED);
        let worker = std::thread::Builder::new()
            .name("vitped-overlay".into())
            .spawn(move || {
                block_sigpipe();
                let Targets { pngs, mut video } = targets;
                for job in jobs {
                    if let Err(e) = write(&job, pngs.as_deref(), video.as_mut()) {
                        return (Err(e), video);
                    }
                }
                (Ok(()), video)
            })
            .map_err(|e| Error::Unsupported(format!("cannot start the overlay writer: {e}")))?;
        Ok(Some(OverlayWriter {
            queue: Some(queue),
            worker: Some(worker),
            video: None,
        }))
    }

    /// Queues `r`'s frame, waiting while the queue is full.
    ///
    /// # Errors
    /// The writer's error (a PNG that could not be written, `ffmpeg`
    /// stopping), once it has stopped on one.
    pub fn push(&mut self, r: &FrameResult) -> Result<()> {
        let job = Job {
            frame: r.frame.clone(),
            tracks: r.tracks.to_vec(),
            poses: r.poses.to_vec(),
            facing: r
                .orientations
                .iter()
                .map(|f| f.map(|f| f.orientation))
                .collect(),
            probs: r.latest.clone(),
        };
        let sent = self.queue.as_ref().is_some_and(|q| q.send(job).is_ok());
        if sent {
            return Ok(());
        }
        // The writer has ended, which it does early only on an error.
        let (ended, video) = self.join();
        self.video = self.video.take().or(video);
        Err(ended.err().unwrap_or_else(stopped))
    }

    /// Waits for every queued frame: how the writer ended (its first
    /// error), and the video writer, for [`VideoWriter::finish`] (or, after
    /// an error, [`VideoWriter::salvage`]).
    pub fn finish(mut self) -> (Result<()>, Option<VideoWriter>) {
        let (ended, video) = self.join();
        (ended, video.or(self.video.take()))
    }

    /// After a failure: the frames queued are written where they can be,
    /// and the video writer is given back for [`VideoWriter::salvage`].
    pub fn salvage(mut self) -> Option<VideoWriter> {
        let (_, video) = self.join();
        video.or(self.video.take())
    }

    fn join(&mut self) -> Ended {
        drop(self.queue.take());
        match self.worker.take().map(JoinHandle::join) {
            Some(Ok(done)) => done,
            Some(Err(_)) => (Err(stopped()), None),
            None => (Ok(()), None),
        }
    }
}

impl Drop for OverlayWriter {
    /// Neither finished nor salvaged: the queued frames are still written,
    /// and a video writer left unfinished removes its partial file.
    fn drop(&mut self) {
        let _ = self.join();
    }
}

/// A write into a pipe whose reader has gone (an `ffmpeg` that stopped)
/// raises SIGPIPE, whose default, which `vitped` restores so that `vitped
/// … | head` ends quietly, ends the whole process without a word. Blocked
/// on the writer's thread, the write fails with EPIPE instead, which
/// becomes an error naming the video (the signal stays pending on a thread
/// that soon ends).
fn block_sigpipe() {
    #[cfg(unix)]
    // SAFETY: the set is initialised before use, and only this thread's
    // signal mask changes.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGPIPE);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
    }
}

fn stopped() -> Error {
    Error::Unsupported("the overlay writer stopped without saying why".into())
}

/// One frame's overlay, drawn, written as `pngs/NNNNNN.png` and piped to
/// the video.
fn write(job: &Job, pngs: Option<&Path>, video: Option<&mut VideoWriter>) -> Result<()> {
    let probs: BTreeMap<&str, f32> = job.probs.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let img = overlay::draw_posed(&job.frame, &job.tracks, &job.poses, &job.facing, &probs)?;
    if let Some(dir) = pngs {
        write_png(dir, job.frame.index, &img)?;
    }
    if let Some(v) = video {
        v.push(img.as_raw())?;
    }
    Ok(())
}

/// `DIR/NNNNNN.png` of frame `index`.
pub fn write_png(dir: &Path, index: usize, img: &image::RgbImage) -> Result<()> {
    let path = dir.join(format!("{index:06}.png"));
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)
        .map_err(|e| Error::data(&path, format!("cannot encode: {e}")))?;
    vitped::io::write_atomically(&path, png.get_ref())
}
