//! `vitped.predict_video`: `vitped predict` from Python.

use std::path::PathBuf;

use pyo3::prelude::*;

use crate::OrPy;

/// A temporary output folder for a run whose files the caller does not
/// want; removed when dropped.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs ``vitped predict`` (docs/STREAMING.md) and returns its rows as a
/// list of ``(frame, track, probability)`` tuples.
///
/// ``source`` is a video file or a folder of frames; ``weights`` a model
/// file (default: the shipped box model); ``tracks`` a track file (default:
/// the detector and tracker find them); ``out`` a folder for
/// ``predictions.csv``, ``summary.csv`` and the overlay frames (default:
/// none is kept). ``args`` are further ``vitped predict`` flags, e.g.
/// ``["--stride", "2", "--video-out", "o.mp4"]``. Ctrl-C raises
/// KeyboardInterrupt after the run removed what it half wrote.
#[pyfunction]
#[pyo3(signature = (source, weights = None, tracks = None, out = None, backend = "auto", args = Vec::new()))]
pub fn predict_video(
    py: Python<'_>,
    source: PathBuf,
    weights: Option<PathBuf>,
    tracks: Option<PathBuf>,
    out: Option<PathBuf>,
    backend: &str,
    args: Vec<String>,
) -> PyResult<Vec<(usize, String, f32)>> {
    let mut argv: Vec<String> = Vec::new();
    let flag = |argv: &mut Vec<String>, f: &str, p: &PathBuf| {
        argv.push(f.into());
        argv.push(p.to_string_lossy().into_owned());
    };
    flag(
        &mut argv,
        if source.is_dir() {
            "--frames"
        } else {
            "--video"
        },
        &source,
    );
    if let Some(w) = &weights {
        flag(&mut argv, "--weights", w);
    }
    if let Some(t) = &tracks {
        flag(&mut argv, "--tracks", t);
    }
    let _scratch = match &out {
        Some(o) => {
            flag(&mut argv, "--out", o);
            None
        }
        None => {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            let dir =
                std::env::temp_dir().join(format!("vitped-predict-{}-{nanos}", std::process::id()));
            flag(&mut argv, "--out", &dir);
            argv.push("--no-overlay".into());
            Some(Scratch(dir))
        }
    };
    argv.extend(["--backend".to_string(), backend.to_string()]);
    argv.extend(args);
    let stop = || Python::attach(|py| py.check_signals()).map_err(|_| vitped::Error::Interrupted);
    let (summary, _) = py
        .detach(|| vitped::cli::predict_from_args(&argv, &stop))
        .or_py()?;
    Ok(summary
        .rows
        .into_iter()
        .map(|r| (r.frame, r.track, r.probability))
        .collect())
}
