//! Pixels: frame sources (image folders, video through ffmpeg), track files,
//! the tracker that makes them from detections, the visual inputs' crop
//! geometry, the streaming predictor and overlays.

pub mod assignment;
pub mod crops;
pub mod detector;
pub mod frames;
pub mod overlay;
pub mod stream;
pub mod tracker;
pub mod tracks;
