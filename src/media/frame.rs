//! One decoded frame, and the limits every frame is held to: read from an
//! image file with its size checked from the header before the pixels are
//! decoded, and a truncated JPEG refused.

use std::path::Path;

use crate::error::{Error, Result};

/// One decoded frame: 8-bit RGB, row-major.
#[derive(Clone, Debug)]
pub struct Frame {
    /// 1-based index in the source.
    pub index: usize,
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height · width · 3` bytes.
    pub rgb: Vec<u8>,
    /// When it was taken, in seconds from the source's first frame (a
    /// video's frame rate, a folder's, a live frame's arrival); `None`:
    /// frames are taken as `1/fps` of the model apart (docs/STREAMING.md).
    pub time: Option<f64>,
    /// When a live source's reader got it: latency is counted from here.
    pub arrived: Option<std::time::Instant>,
}

impl Frame {
    /// Frame `index` of `width`×`height` RGB bytes, untimed.
    pub fn new(index: usize, width: usize, height: usize, rgb: Vec<u8>) -> Frame {
        Frame {
            index,
            width,
            height,
            rgb,
            time: None,
            arrived: None,
        }
    }

    /// The frame taken at `time` seconds.
    #[must_use]
    pub fn at(mut self, time: f64) -> Frame {
        self.time = Some(time);
        self
    }

    /// One source, one frame size (detector and crop plans are made for the
    /// first): `first` is set by the first frame, later ones must match it.
    ///
    /// # Errors
    /// [`Error::Input`] naming this frame's size and the first's.
    pub fn check_same_size(&self, first: &mut Option<[usize; 2]>) -> Result<()> {
        let size = [self.height, self.width];
        let want = *first.get_or_insert(size);
        if size != want {
            return Err(Error::input(
                "frames",
                format!(
                    "frame {} is {}x{}, but the first frame is {}x{}: one source, one frame size",
                    self.index, size[1], size[0], want[1], want[0]
                ),
            ));
        }
        Ok(())
    }

    /// Decodes an image file (PNG, JPEG, ...) as frame `index`.
    ///
    /// # Errors
    /// [`Error::Data`] naming the file when it is not a readable image or
    /// is outside [`check_frame_size`]'s limits (checked from its header,
    /// before the pixels are decoded), or is a truncated JPEG.
    pub fn read(path: &Path, index: usize) -> Result<Frame> {
        let bad = |why: String| Error::data(path, why);
        // The header first: a size over the limit is refused before the
        // decoder allocates for it.
        let (w, h) =
            image::image_dimensions(path).map_err(|e| bad(format!("not a readable image: {e}")))?;
        let (w, h) = (w as usize, h as usize);
        check_frame_size(w, h).map_err(bad)?;
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        check_whole(&bytes).map_err(|why| bad(why.into()))?;
        let img = image::load_from_memory(&bytes)
            .map_err(|e| bad(format!("not a readable image: {e}")))?
            .to_rgb8();
        Ok(Frame::new(index, w, h, img.into_raw()))
    }

    /// The pixels as `[H, W, 3]` f32 in [0, 1].
    pub fn to_f32(&self) -> Vec<f32> {
        self.rgb.iter().map(|&v| v as f32 / 255.0).collect()
    }
}

/// A JPEG must end with its end-of-image marker (JPEG decoders fill what a
/// truncated file lacks with grey, without a word); PNG's decoder finds
/// truncation itself.
fn check_whole(bytes: &[u8]) -> std::result::Result<(), &'static str> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        let end = bytes.iter().rposition(|&b| b != 0).unwrap_or(0);
        if end < 1 || bytes[end - 1..=end] != [0xFF, 0xD9] {
            return Err("is truncated: its JPEG data stops before the end-of-image marker");
        }
    }
    Ok(())
}

/// The largest frame side accepted (8K video is 7,680).
pub const MAX_FRAME_SIDE: usize = 16_384;

/// The most pixels a frame may have (8K UHD has 33.2 million).
pub const MAX_FRAME_PIXELS: usize = 40_000_000;

/// A frame size within [`MAX_FRAME_SIDE`] and [`MAX_FRAME_PIXELS`], or why not.
pub fn check_frame_size(w: usize, h: usize) -> std::result::Result<(), String> {
    if w == 0 || h == 0 || w.max(h) > MAX_FRAME_SIDE || w * h > MAX_FRAME_PIXELS {
        return Err(format!(
            "{w}×{h} is outside the frame limits: 1..={MAX_FRAME_SIDE} per side, at most \
             {MAX_FRAME_PIXELS} pixels (docs/LIMITS.md)"
        ));
    }
    Ok(())
}
