//! The pipeline from C, one frame at a time (`Pipeline::push`): make it
//! once, push each RGB frame, read each tracked pedestrian of that frame.

use std::ffi::{c_char, CString};
use std::path::Path;

use super::options::{options_of, VitpedOptions};
use super::{backend_of, give, guard, handle, take, text, Failure, VitpedModel, VitpedStatus};
use crate::media::frames::Frame;
use crate::perception::detector::Detector;
use crate::perception::pose::PoseEstimator;
use crate::runtime::pipeline::{reads_pose, Pipeline, PipelineOptions};

/// A pipeline and the pedestrians of the last frame pushed.
pub struct VitpedPipeline {
    pipeline: Pipeline,
    tracks: Vec<CString>,
    last: Vec<VitpedPedestrian>,
}

/// One tracked pedestrian of the last frame pushed.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct VitpedPedestrian {
    /// The track's id, NUL-terminated; valid until the next push.
    pub track: *const c_char,
    /// Left, frame pixels.
    pub x1: f32,
    /// Top.
    pub y1: f32,
    /// Right.
    pub x2: f32,
    /// Bottom.
    pub y2: f32,
    /// p(crossing), where `has_probability` is 1.
    pub probability: f32,
    /// 0 while the track's window is filling.
    pub has_probability: i32,
}

/// Makes a pipeline for a live camera over `model` (NULL: the shipped
/// pixel model) on `backend` (`VITPED_BACKEND_*`) with plan `options`
/// (NULL: the defaults): the detector file `detector` (NULL: the shipped
/// NanoDet-g) and the tracker find the pedestrians, and the pose file
/// `pose` (NULL: the shipped MoveNet) runs where the model reads pose or
/// orientation.
///
/// # Safety
/// `model` and `options` are NULL or live handles; `detector` and `pose`
/// NULL or NUL-terminated paths; `out` points to storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_pipeline_new(
    model: *const VitpedModel,
    detector: *const c_char,
    pose: *const c_char,
    backend: i32,
    options: *const VitpedOptions,
    out: *mut *mut VitpedPipeline,
) -> VitpedStatus {
    guard(|| {
        let b = backend_of(backend, options_of(options))?;
        let shipped;
        let model = match model.as_ref() {
            Some(m) => &m.model,
            None => {
                shipped = shipped_pixel()?;
                &shipped
            }
        };
        let detector = match detector.is_null() {
            true => shipped_detector()?,
            false => Detector::load(Path::new(text(detector, "detector")?))?,
        };
        let estimator = match (reads_pose(model), pose.is_null()) {
            (false, _) => None,
            (true, true) => Some(shipped_pose()?),
            (true, false) => Some(PoseEstimator::load(Path::new(text(pose, "pose")?))?),
        };
        let opts = PipelineOptions::default();
        let pipeline = Pipeline::live_with(model, &b, opts, detector, estimator)?;
        give(
            out,
            VitpedPipeline {
                pipeline,
                tracks: Vec::new(),
                last: Vec::new(),
            },
        )
    })
}

/// Runs one frame, `width × height` RGB bytes row by row (`rgb` holds
/// `width · height · 3`), taken at `time` seconds (the camera's timestamp;
/// NaN: when this call came), through every stage; `*count` is then the
/// number of tracked pedestrians, read with `vitped_pipeline_pedestrian`.
/// Times must grow from frame to frame.
///
/// # Safety
/// `pipeline` is a live handle; `rgb` holds `width · height · 3` bytes;
/// `count` points to a `size_t`.
#[no_mangle]
pub unsafe extern "C" fn vitped_pipeline_push(
    pipeline: *mut VitpedPipeline,
    rgb: *const u8,
    width: usize,
    height: usize,
    time: f64,
    count: *mut usize,
) -> VitpedStatus {
    guard(|| {
        let p = handle(pipeline, "pipeline")?;
        let count = handle(count, "count")?;
        let frame = frame_of(rgb, width, height)?;
        let out = p.pipeline.push(frame, (!time.is_nan()).then_some(time))?;
        p.tracks = out
            .pedestrians
            .iter()
            .map(|d| CString::new(d.track.replace('\0', "")).unwrap_or_default())
            .collect();
        p.last = out
            .pedestrians
            .iter()
            .zip(&p.tracks)
            .map(|(d, t)| VitpedPedestrian {
                track: t.as_ptr(),
                x1: d.bbox[0] as f32,
                y1: d.bbox[1] as f32,
                x2: d.bbox[2] as f32,
                y2: d.bbox[3] as f32,
                probability: d.probability.unwrap_or(f32::NAN),
                has_probability: i32::from(d.probability.is_some()),
            })
            .collect();
        *count = p.last.len();
        Ok(())
    })
}

/// Pedestrian `index` of the last frame pushed into `*out`.
///
/// # Safety
/// `pipeline` is a live handle; `out` points to a `VitpedPedestrian`.
#[no_mangle]
pub unsafe extern "C" fn vitped_pipeline_pedestrian(
    pipeline: *const VitpedPipeline,
    index: usize,
    out: *mut VitpedPedestrian,
) -> VitpedStatus {
    guard(|| {
        let p = handle(pipeline.cast_mut(), "pipeline")?;
        let out = handle(out, "out")?;
        let Some(d) = p.last.get(index) else {
            return Err(Failure::argument(
                "index",
                format!("{index}: the last frame has {} pedestrians", p.last.len()),
            ));
        };
        *out = *d;
        Ok(())
    })
}

/// Frees a pipeline; NULL is ignored.
///
/// # Safety
/// `pipeline` is NULL or a live handle, not used again after.
#[no_mangle]
pub unsafe extern "C" fn vitped_pipeline_free(pipeline: *mut VitpedPipeline) {
    take(pipeline);
}

/// The frame `rgb` points to, its size checked before anything is read.
///
/// # Safety
/// `rgb` holds `width · height · 3` bytes.
unsafe fn frame_of(rgb: *const u8, width: usize, height: usize) -> Result<Frame, Failure> {
    if rgb.is_null() {
        return Err(Failure::argument("rgb", "is NULL"));
    }
    crate::media::frame::check_frame_size(width, height)
        .map_err(|why| Failure::argument("width/height", why))?;
    let bytes = std::slice::from_raw_parts(rgb, width * height * 3);
    Ok(Frame::new(1, width, height, bytes.to_vec()))
}

#[cfg(feature = "shipped")]
fn shipped_pixel() -> crate::Result<crate::Model> {
    crate::Model::shipped_pixel()
}

#[cfg(feature = "shipped")]
fn shipped_detector() -> crate::Result<Detector> {
    Detector::shipped()
}

#[cfg(feature = "shipped")]
fn shipped_pose() -> crate::Result<PoseEstimator> {
    PoseEstimator::shipped()
}

#[cfg(not(feature = "shipped"))]
fn shipped_pixel() -> crate::Result<crate::Model> {
    Err(no_shipped("model"))
}

#[cfg(not(feature = "shipped"))]
fn shipped_detector() -> crate::Result<Detector> {
    Err(no_shipped("detector"))
}

#[cfg(not(feature = "shipped"))]
fn shipped_pose() -> crate::Result<PoseEstimator> {
    Err(no_shipped("pose estimator"))
}

#[cfg(not(feature = "shipped"))]
fn no_shipped(what: &str) -> crate::Error {
    crate::Error::Unsupported(format!(
        "this build of vitped has no shipped {what} (built without the `shipped` feature): pass a file"
    ))
}
