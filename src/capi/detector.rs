//! Detector handles: the person detector (docs/DETECTOR.md) on frames the
//! caller holds, planned once per frame size.

use std::ffi::c_char;
use std::path::Path;

use super::options::{options_of, VitpedOptions};
use super::{backend_of, give, guard, handle, take, text, Failure, VitpedStatus};
use crate::media::frame::Frame;
use crate::perception::detector::{DecodeOptions, Detector, FrameDetector};

/// A planned detector (opaque): `vitped_detector_load`,
/// `vitped_detector_free`. One thread at a time.
pub struct VitpedDetector {
    detector: FrameDetector,
}

/// One person box in frame pixels, and its score.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct VitpedBox {
    /// Left.
    pub x1: f32,
    /// Top.
    pub y1: f32,
    /// Right.
    pub x2: f32,
    /// Bottom.
    pub y2: f32,
    /// The person score (0..1).
    pub score: f32,
}

/// Loads a detector file, or the shipped NanoDet-g when `path` is NULL,
/// on `backend` (`VITPED_BACKEND_*`), with `vitped detect`'s defaults
/// (person score > 0.35, NMS IoU 0.6, at most 100 boxes).
///
/// # Safety
/// `path` is NULL or a NUL-terminated string; `out` points to storage for
/// a pointer.
#[no_mangle]
pub unsafe extern "C" fn vitped_detector_load(
    path: *const c_char,
    backend: i32,
    out: *mut *mut VitpedDetector,
) -> VitpedStatus {
    vitped_detector_load_with(path, backend, std::ptr::null(), out)
}

/// `vitped_detector_load` with plan `options` (NULL: the defaults).
///
/// # Safety
/// As `vitped_detector_load`; `options` is NULL or a live options handle.
#[no_mangle]
pub unsafe extern "C" fn vitped_detector_load_with(
    path: *const c_char,
    backend: i32,
    options: *const VitpedOptions,
    out: *mut *mut VitpedDetector,
) -> VitpedStatus {
    guard(|| {
        let detector = if path.is_null() {
            shipped()?
        } else {
            Detector::load(Path::new(text(path, "path")?))?
        };
        let detector = FrameDetector::new(
            detector,
            backend_of(backend, options_of(options))?,
            DecodeOptions::default(),
        );
        give(out, VitpedDetector { detector })
    })
}

#[cfg(feature = "shipped")]
fn shipped() -> crate::Result<Detector> {
    Detector::shipped()
}

#[cfg(not(feature = "shipped"))]
fn shipped() -> crate::Result<Detector> {
    Err(crate::Error::Unsupported(
        "this build of vitped has no shipped detector (built without the `shipped` feature): \
         pass a detector file's path"
            .into(),
    ))
}

/// Finds people in one RGB frame (`height` rows of `width · 3` bytes, no
/// padding). Writes up to `capacity` boxes, best first, into `boxes`, and
/// how many were found into `*count` (more than `capacity` means some were
/// left out).
///
/// # Safety
/// `detector` is a live detector handle; `rgb` holds `width · height · 3`
/// bytes; `boxes` has room for `capacity` boxes (or is NULL with
/// `capacity` 0); `count` points to writable storage.
#[no_mangle]
pub unsafe extern "C" fn vitped_detector_detect(
    detector: *mut VitpedDetector,
    rgb: *const u8,
    width: usize,
    height: usize,
    boxes: *mut VitpedBox,
    capacity: usize,
    count: *mut usize,
) -> VitpedStatus {
    guard(|| {
        let d = handle(detector, "detector")?;
        if rgb.is_null() || count.is_null() || (boxes.is_null() && capacity > 0) {
            return Err(Failure::argument("rgb, boxes, count", "NULL"));
        }
        crate::media::frame::check_frame_size(width, height)
            .map_err(|why| Failure::argument("width, height", why))?;
        let pixels = std::slice::from_raw_parts(rgb, width * height * 3);
        let frame = Frame::new(1, width, height, pixels.to_vec());
        let found = d.detector.detect(&frame)?;
        *count = found.len();
        for (slot, b) in (0..capacity).zip(&found) {
            *boxes.add(slot) = VitpedBox {
                x1: b.bbox[0] as f32,
                y1: b.bbox[1] as f32,
                x2: b.bbox[2] as f32,
                y2: b.bbox[3] as f32,
                score: b.score,
            };
        }
        Ok(())
    })
}

/// Frees a detector (NULL is ignored).
///
/// # Safety
/// `detector` is NULL or a live detector handle, not used after this call.
#[no_mangle]
pub unsafe extern "C" fn vitped_detector_free(detector: *mut VitpedDetector) {
    take(detector);
}
