//! Convolutional networks: the layer list a detector or pose file's
//! config holds ([`layers`]) and the one builder that turns it into engine
//! ops ([`Build`]), shared by `perception::detector` and
//! `perception::pose`.

mod build;
pub use build::Folded;
pub mod layers;

pub(crate) use build::{Build, Image};
