//! Pixels: frame sources (image folders, video through ffmpeg), track files,
//! the tracker that makes them from detections, the visual inputs' crop
//! geometry, the pose estimator, orientation and the scene from pixels, the
//! streaming predictor, the whole pipeline from frames to probabilities, and
//! overlays.

pub mod assignment;
pub mod crops;
pub mod detector;
pub mod frame;
pub mod frames;
pub mod orientation;
#[cfg(feature = "overlay")]
pub mod overlay;
pub mod pipeline;
pub mod pose;
pub mod scene;
pub mod stream;
pub mod tracker;
pub mod tracks;
pub mod video;
