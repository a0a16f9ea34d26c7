//! Pixels: frame sources (image folders, video through ffmpeg), track files,
//! the visual inputs' crop geometry, the streaming predictor and overlays.

pub mod crops;
pub mod frames;
pub mod overlay;
pub mod stream;
pub mod tracks;
