//! Running models: where a graph runs ([`backend`]: a device and the
//! [`options`] its plans are made with), the [`plan`] a backend makes of a
//! graph, a model planned for a batch ([`session`]), and the streaming
//! runtime over tracks ([`stream`]: one window per track, batched into the
//! model's plan) and over frames ([`pipeline`]: detect, track, pose, crop,
//! predict).

pub mod backend;
pub mod options;
pub mod pipeline;
pub mod plan;
pub mod ranges;
mod resample;
pub mod session;
pub mod stream;
