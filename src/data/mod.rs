//! Data: the JAAD reader and the benchmark's sequences and features.

pub mod jaad;
pub mod sequences;
