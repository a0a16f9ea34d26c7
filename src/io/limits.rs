//! The largest sizes vitped accepts, checked before anything is allocated.
//! Each bound is far above every VIT-Ped model and JAAD file and keeps every
//! size product below 2^63, so size arithmetic cannot overflow. The table
//! with the reasons is `docs/LIMITS.md`.
#![warn(missing_docs)]

/// Frames per clip (`frames`; JAAD windows are 16).
pub const MAX_FRAMES: usize = 256;
/// `d_model`, `mlp_dim`, fusion widths, LSTM sizes.
pub const MAX_WIDTH: usize = 16_384;
/// Attention heads of one encoder.
pub const MAX_HEADS: usize = 256;
/// Encoder layers of one stream or fusion, and hidden layers of `concat_ffn`.
pub const MAX_LAYERS: usize = 256;
/// `image_size` per side.
pub const MAX_IMAGE_SIDE: usize = 1024;
/// Tokens of one encoder's sequence.
pub const MAX_TOKENS: usize = 16_384;
/// Members of an ensemble.
pub const MAX_MEMBERS: usize = 64;
/// Parameters of one model (1 GiB of f32).
pub const MAX_PARAMETERS: u64 = 1 << 28;
/// Samples per batch (`--batch`).
pub const MAX_BATCH: usize = 65_536;
/// Memory one plan may allocate for inputs and intermediates.
pub const MAX_PLAN_BYTES: u64 = 16 << 30;
/// Bytes of one file read whole (XML annotations, configs).
pub const MAX_TEXT_FILE_BYTES: u64 = 256 << 20;
/// Element nesting depth of an XML file (JAAD's is 4).
pub const MAX_XML_DEPTH: usize = 256;
/// Frames of one annotated video (`<size>`, frame ids; JAAD's longest has 1,200).
pub const MAX_VIDEO_FRAMES: u64 = 1_000_000;
/// Detections of one frame given to the tracker (its matching is cubic in them).
pub const MAX_DETECTIONS_PER_FRAME: usize = 1024;
/// |coordinate| of a box, pixels.
pub const MAX_COORDINATE: f32 = 1.0e6;

/// `v` if it is at most `max`, else a message naming `what` and the limit.
pub fn at_most(v: usize, max: usize, what: &str) -> Result<usize, String> {
    if v > max {
        Err(format!(
            "{what} is {v}, over the limit of {max} (docs/LIMITS.md)"
        ))
    } else {
        Ok(v)
    }
}
