//! Data: the JAAD reader, the benchmark's sequences, and the features that
//! turn them into model inputs.

pub mod context;
pub mod features;
pub mod jaad;
pub mod noise;
pub mod sequences;
pub mod xml;
