//! Pixels in and out: a frame and its limits ([`frame`]), frame sources
//! ([`frames`]: folders of images, [`video`] files and [`live`] streams
//! through ffmpeg), and
//! overlays drawn on frames ([`overlay`], feature `overlay`).

pub mod frame;
pub mod frames;
pub mod live;
#[cfg(feature = "overlay")]
pub mod overlay;
pub mod video;
