//! Library messages in the command line's words. The library names its own
//! fields and calls (`PlanOptions::kernels`, `StreamOptions::max_tracks`,
//! `` `Backend::cpu` ``), since a Python or C caller has no flags; here
//! each name becomes the flag that sets it, so `vitped` says `--kernels`.

use vitped::runtime::options::PlanOptions;

/// Whole phrases first, where a word-for-word swap would read badly.
const PHRASES: &[(&str, &str)] = &[
    ("load it with `Detector::load`", "pass it as --detector"),
    (
        "load it with `PoseEstimator::load`",
        "pass it as --pose-weights",
    ),
    ("load it with `Model::load`", "pass it as --weights"),
    ("the CPU backend (`Backend::cpu`)", "--backend cpu"),
    (
        "(`Backend::gpu` runs the adapter)",
        "(`--backend gpu` runs it)",
    ),
    (
        "`Model::init` makes weights",
        "`vitped init --config` makes weights",
    ),
    ("(a strict source)", "(--strict)"),
];

/// The library's names and the flags that set them.
const NAMES: &[(&str, &str)] = &[
    ("PipelineOptions::stride", "--stride"),
    ("PipelineOptions::pose_every", "--pose-every"),
    ("StreamOptions::max_tracks", "--max-tracks"),
    ("`FrameSource::folder`", "--frames"),
    ("`FrameSource::video`", "--video"),
    ("`Backend::cpu`", "`--backend cpu`"),
    ("`Backend::gpu`", "`--backend gpu`"),
];

/// The flag of plan option `name`: `cpu_split` is `--cpu-split`.
pub fn option_flag(name: &str) -> String {
    format!("--{}", name.replace('_', "-"))
}

/// Variables older than the rule `VITPED_` + the option's name.
const OPTION_ENV: &[(&str, &str)] = &[
    ("gpu_timeout", "VITPED_GPU_TIMEOUT_S"),
    ("cpu_parts_per_thread", "VITPED_CPU_PARTS"),
];

/// The environment variable the command line reads for plan option `name`.
pub fn option_env(name: &str) -> String {
    OPTION_ENV.iter().find(|(n, _)| *n == name).map_or_else(
        || format!("VITPED_{}", name.to_uppercase()),
        |(_, e)| e.to_string(),
    )
}

/// Other names a plan option's flag answers to.
pub fn option_alias(name: &str) -> Option<&'static str> {
    (name == "kernels").then_some("linear")
}

/// `message` with every library name it holds replaced by its flag.
pub fn in_flags(message: &str) -> String {
    let mut text = message.to_string();
    for (from, to) in PHRASES.iter().chain(NAMES) {
        text = text.replace(from, to);
    }
    // Longest names first: `PlanOptions::f16_weights` before a shorter
    // name that is its prefix.
    let mut options: Vec<_> = PlanOptions::OPTIONS.iter().collect();
    options.sort_by_key(|o| std::cmp::Reverse(o.name.len()));
    for o in options {
        text = text.replace(&format!("PlanOptions::{}", o.name), &option_flag(o.name));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn library_names_become_flags() {
        let m = "PlanOptions::cpu_parts_per_thread: must be 1 to 64; set PlanOptions::kernels to blocked";
        assert_eq!(
            in_flags(m),
            "--cpu-parts-per-thread: must be 1 to 64; set --kernels to blocked"
        );
        assert_eq!(
            in_flags("StreamOptions::max_tracks: must be at least 1"),
            "--max-tracks: must be at least 1"
        );
        assert!(
            in_flags("a hardware GPU, or the CPU backend (`Backend::cpu`)")
                .ends_with("or --backend cpu")
        );
    }
}
