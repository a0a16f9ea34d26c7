//! What the camera sees: the person [`detector`], the [`pose`] estimator,
//! track files ([`tracks`]) and the SORT [`tracker`] that makes them from
//! detections (with its [`assignment`]), body [`orientation`] from
//! keypoints and motion, the [`scene`] from the detector's other classes,
//! and the visual inputs' crop geometry ([`crops`]).

pub mod assignment;
pub mod crops;
pub mod detector;
pub mod orientation;
pub mod pose;
pub mod scene;
pub mod tracker;
pub mod tracks;
