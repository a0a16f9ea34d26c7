//! Files the build carries, so that an installed binary needs no checkout:
//! the shipped detector, pose estimator, box model and pixel-path model (embedded with feature `shipped`),
//! and the lookup of the demo's footage and annotations, which are found at
//! run time beside the executable (`docs/STREAMING.md`, "Installed").

use std::path::{Path, PathBuf};

/// `weights/nanodet-g-416.safetensors` (NanoDet-g, Apache-2.0; `weights/LICENSE-nanodet`).
#[cfg(feature = "shipped")]
pub const DETECTOR: &[u8] = include_bytes!("../../weights/nanodet-g-416.safetensors");
/// How the embedded detector is named in messages.
pub const DETECTOR_NAME: &str = "weights/nanodet-g-416.safetensors (shipped)";

/// `weights/movenet-lightning.safetensors` (MoveNet lightning, Apache-2.0; `weights/LICENSE-movenet`).
#[cfg(feature = "shipped")]
pub const POSE: &[u8] = include_bytes!("../../weights/movenet-lightning.safetensors");
/// How the embedded pose estimator is named in messages.
pub const POSE_NAME: &str = "weights/movenet-lightning.safetensors (shipped)";

/// `weights/bbox-only-jaad_all.safetensors`, the demo's model.
#[cfg(feature = "shipped")]
pub const BBOX_MODEL: &[u8] = include_bytes!("../../weights/bbox-only-jaad_all.safetensors");
/// How the embedded box model is named in messages.
pub const BBOX_MODEL_NAME: &str = "weights/bbox-only-jaad_all.safetensors (shipped)";

/// `weights/pixel-jaad_beh.safetensors`, the demo's model: what a camera gives.
#[cfg(feature = "shipped")]
pub const PIXEL_MODEL: &[u8] = include_bytes!("../../weights/pixel-jaad_beh.safetensors");
/// How the embedded pixel-path model is named in messages.
pub const PIXEL_MODEL_NAME: &str = "weights/pixel-jaad_beh.safetensors (shipped)";

/// Where data files are looked for, in order: `explicit` (a data folder the
/// caller names), the folders holding `exe` and its three parents (a
/// checkout's `target/release/vitped` finds the checkout), `exe`'s
/// `../share/vitped` (an install root), then `fallback` (the build's
/// checkout, where it still exists).
pub fn search_path(explicit: Option<&Path>, exe: Option<&Path>, fallback: &Path) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = explicit.map(Path::to_path_buf).into_iter().collect();
    if let Some(dir) = exe.and_then(Path::parent) {
        dirs.extend(dir.ancestors().take(4).map(Path::to_path_buf));
        if let Some(root) = dir.parent() {
            dirs.push(root.join("share").join("vitped"));
        }
    }
    dirs.push(fallback.to_path_buf());
    dirs
}

/// The first `dir/rel` of `dirs` that exists; else the list of places tried.
///
/// # Errors
/// The paths it looked at, for the message.
pub fn find(dirs: &[PathBuf], rel: &str) -> Result<PathBuf, Vec<PathBuf>> {
    let tried: Vec<PathBuf> = dirs.iter().map(|d| d.join(rel)).collect();
    match tried.iter().find(|p| p.exists()) {
        Some(p) => Ok(p.clone()),
        None => Err(tried),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_install_root_and_a_checkout_are_both_searched() {
        let dirs = search_path(
            Some(Path::new("/data")),
            Some(Path::new("/opt/t/bin/vitped")),
            Path::new("/src/vitped"),
        );
        let want: Vec<PathBuf> = [
            "/data",
            "/opt/t/bin",
            "/opt/t",
            "/opt",
            "/",
            "/opt/t/share/vitped",
            "/src/vitped",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        assert_eq!(dirs, want);
        let tmp = std::env::temp_dir();
        let found = find(&[PathBuf::from("/nonexistent"), tmp.clone()], ".");
        assert_eq!(found, Ok(tmp.join(".")));
        assert!(find(&dirs, "no/such/file").is_err());
    }
}
