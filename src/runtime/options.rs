//! How a graph runs, chosen in one place: [`PlanOptions`] is what a caller
//! asks for (every field may be left to the adapter), [`PlanOptions::resolve`]
//! the one function that turns it and an adapter's [`AdapterFacts`] into the
//! [`Resolved`] choices a plan is made with. `vitped info` prints the same
//! resolution, so what it says is what a plan gets. The library reads no
//! environment variable: the command line maps its flags and variables
//! onto these fields.

use std::sync::Arc;
use std::time::Duration;

use crate::error::{Error, Result};

/// Which kernels compute linear layers, LayerNorms and attention on a GPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelFamily {
    /// 4×4 outputs per invocation, no workgroup memory, one invocation per
    /// LayerNorm row (software adapters: their barriers are costly).
    Blocked,
    /// 64×64 tiles in workgroup memory, a workgroup per LayerNorm row
    /// (hardware GPUs).
    Tiled,
    /// 2×8 outputs per invocation with weights, keys and values handed across
    /// an 8-lane subgroup (software adapters with 8-lane subgroups: lavapipe
    /// on 256-bit SIMD, where every per-lane load is a gather).
    Subgroup,
}

/// Which kernel computes ungrouped convolutions whose input channels are a
/// multiple of 4 (`docs/DETECTOR.md`); the others always run the direct one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvKernel {
    /// Implicit GEMM, 4 pixels × 4 channels per invocation, vec4 loads.
    Blocked,
    /// 2 pixels × 8 channels per invocation, filters shared across an
    /// 8-lane subgroup (lavapipe); small layers still take the blocked one.
    Subgroup,
    /// One output per invocation.
    Direct,
}

/// What a plan reports of itself when [`PlanOptions::on_plan`] is set.
#[derive(Clone, Debug)]
pub struct PlanReport {
    /// `cpu`, or `gpu: ` and the adapter.
    pub backend: String,
    /// The choices the plan was made with.
    pub options: Resolved,
    /// Each op of the planned graph: its name and the kernels it runs
    /// (GPU: pipeline names; CPU: the op's own name).
    pub ops: Vec<(String, Vec<&'static str>)>,
}

/// Called with every plan a backend makes (e.g. `--show-plan` prints it).
pub type PlanHook = Arc<dyn Fn(&PlanReport) + Send + Sync>;

/// A value an option takes, read from and written as text, so the command
/// line, Python's keywords and the C API share one parser.
pub trait OptionValue: Sized {
    /// The values accepted, for help text and messages.
    const ACCEPTS: &'static str;
    /// Whether the option named alone, with no value, means true.
    const SWITCH: bool = false;
    /// The named values and what each means, for a choice among names.
    const CHOICES: &'static [(&'static str, &'static str)] = &[];
    /// `text` as a value, or what is wrong with it.
    fn parse_text(text: &str) -> std::result::Result<Self, String>;
    /// The value as `parse_text` reads it back.
    fn text(&self) -> String;
    /// The value as `vitped info` and `--show-plan` print it.
    fn shown(&self) -> String {
        self.text()
    }
}

impl OptionValue for bool {
    const ACCEPTS: &'static str = "true|false";
    const SWITCH: bool = true;
    fn parse_text(text: &str) -> std::result::Result<Self, String> {
        match text.to_ascii_lowercase().as_str() {
            "true" | "1" | "yes" | "on" | "y" => Ok(true),
            "false" | "0" | "no" | "off" | "n" => Ok(false),
            _ => Err(format!("{text:?} is not true or false")),
        }
    }
    fn text(&self) -> String {
        if *self { "true" } else { "false" }.into()
    }
    fn shown(&self) -> String {
        if *self { "on" } else { "off" }.into()
    }
}

impl OptionValue for usize {
    const ACCEPTS: &'static str = "a whole number";
    fn parse_text(text: &str) -> std::result::Result<Self, String> {
        text.trim()
            .parse()
            .map_err(|_| format!("{text:?} is not a whole number"))
    }
    fn text(&self) -> String {
        self.to_string()
    }
}

/// Durations are written in seconds.
impl OptionValue for Duration {
    const ACCEPTS: &'static str = "seconds";
    fn parse_text(text: &str) -> std::result::Result<Self, String> {
        match text.trim().parse::<f64>() {
            Ok(s) if s.is_finite() && s > 0.0 && s < 1e9 => Ok(Duration::from_secs_f64(s)),
            _ => Err(format!(
                "must be a positive number of seconds, not {text:?}"
            )),
        }
    }
    fn text(&self) -> String {
        self.as_secs_f64().to_string()
    }
    fn shown(&self) -> String {
        format!("{} s", self.as_secs_f64())
    }
}

/// `auto` leaves the choice to the adapter.
impl<T: OptionValue> OptionValue for Option<T> {
    const ACCEPTS: &'static str = T::ACCEPTS;
    const CHOICES: &'static [(&'static str, &'static str)] = T::CHOICES;
    fn parse_text(text: &str) -> std::result::Result<Self, String> {
        match text {
            "auto" => Ok(None),
            t => T::parse_text(t).map(Some),
        }
    }
    fn text(&self) -> String {
        self.as_ref().map_or("auto".into(), T::text)
    }
}

/// `OptionValue` for an enum of unit variants, named in lower case, each
/// with a line of help.
macro_rules! named_choices {
    ($ty:ident, $accepts:literal, $($variant:ident = $text:literal: $help:literal),+ $(,)?) => {
        impl OptionValue for $ty {
            const ACCEPTS: &'static str = $accepts;
            const CHOICES: &'static [(&'static str, &'static str)] = &[$(($text, $help)),+];
            fn parse_text(text: &str) -> std::result::Result<Self, String> {
                match text.to_ascii_lowercase().as_str() {
                    $($text => Ok($ty::$variant),)+
                    _ => Err(format!("{text:?} is not one of {}", Self::ACCEPTS)),
                }
            }
            fn text(&self) -> String {
                match self { $($ty::$variant => $text.into()),+ }
            }
        }
    };
}
named_choices!(KernelFamily, "blocked|tiled|subgroup",
    Blocked = "blocked": "4×4 outputs per invocation, no workgroup memory, one invocation per LayerNorm row (software adapters: their barriers are costly)",
    Tiled = "tiled": "64×64 tiles in workgroup memory, a workgroup per LayerNorm row (hardware GPUs)",
    Subgroup = "subgroup": "2×8 outputs per invocation with weights, keys and values handed across an 8-lane subgroup (software adapters with 8-lane subgroups: lavapipe on 256-bit SIMD, where every per-lane load is a gather)",
);
named_choices!(ConvKernel, "blocked|subgroup|direct",
    Blocked = "blocked": "Implicit GEMM, 4 pixels × 4 channels per invocation, vec4 loads",
    Subgroup = "subgroup": "2 pixels × 8 channels per invocation, filters shared across an 8-lane subgroup (lavapipe); small layers still take the blocked one",
    Direct = "direct": "One output per invocation",
);

/// One plan option as every front end sees it: the command line makes its
/// flag from this, Python its keyword, the C API its name.
#[derive(Clone, Copy, Debug)]
pub struct OptionInfo {
    /// The field of [`PlanOptions`] (Python's keyword, the C API's name).
    pub name: &'static str,
    /// The values accepted.
    pub accepts: &'static str,
    /// For a choice among names: each name and what it means.
    pub choices: &'static [(&'static str, &'static str)],
    /// Whether naming the option alone means true (a boolean).
    pub switch: bool,
    /// One line of help.
    pub help: &'static str,
}

/// Declares every plan option once: the fields of [`PlanOptions`] and
/// [`Resolved`], their defaults, their resolution, the printout and the
/// table the command line, Python and C are made from.
macro_rules! plan_options {
    ($(
        $(#[doc = $doc:literal])+
        $name:ident: $ty:ty = $default:expr =>
            $rty:ty = |$v:ident, $facts:ident| $resolve:expr;
            shown $label:literal, help $help:literal;
    )*) => {
        /// What a caller asks of a plan. `None` and the defaults leave a
        /// choice to the adapter ([`PlanOptions::resolve`]). Every field is
        /// declared once, in `options.rs`'s table.
        #[derive(Clone)]
        pub struct PlanOptions {
            $($(#[doc = $doc])+ pub $name: $ty,)*
            /// Called with a report of every plan made.
            pub on_plan: Option<PlanHook>,
        }

        impl Default for PlanOptions {
            fn default() -> Self {
                PlanOptions { $($name: $default,)* on_plan: None }
            }
        }

        impl std::fmt::Debug for PlanOptions {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct("PlanOptions")
                    $(.field(stringify!($name), &self.$name))*
                    .field("on_plan", &self.on_plan.is_some())
                    .finish()
            }
        }

        /// The choices a plan is made with, every one decided.
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct Resolved {
            $($(#[doc = $doc])+ pub $name: $rty,)*
        }

        impl PlanOptions {
            /// Every option, in declaration order.
            pub const OPTIONS: &'static [OptionInfo] = &[$(OptionInfo {
                name: stringify!($name),
                accepts: <$ty as OptionValue>::ACCEPTS,
                choices: <$ty as OptionValue>::CHOICES,
                switch: <$ty as OptionValue>::SWITCH,
                help: $help,
            }),*];

            /// The one place defaults are chosen per adapter (see each
            /// option's resolution in the table).
            pub fn resolve(&self, facts: &AdapterFacts) -> Resolved {
                Resolved {$($name: {
                    let ($v, $facts) = (&self.$name, facts);
                    $resolve
                },)*}
            }

            /// Sets option `name` (a field's name) from text.
            ///
            /// # Errors
            /// [`Error::Field`] naming the option, for an unknown name (listing
            /// the known ones) or a value it cannot take.
            pub fn set(&mut self, name: &str, value: &str) -> Result<()> {
                let field = |m: String| Error::field(format!("PlanOptions::{name}"), m);
                // Set on a copy: a value the checks refuse leaves `self` as it was.
                let mut next = self.clone();
                match name {
                    $(stringify!($name) => {
                        next.$name = <$ty as OptionValue>::parse_text(value).map_err(field)?;
                    })*
                    _ => return Err(Error::field("PlanOptions", format!(
                        "{name:?} is not an option; the options are {}",
                        Self::OPTIONS.iter().map(|o| o.name).collect::<Vec<_>>().join(", ")
                    ))),
                }
                next.check()?;
                *self = next;
                Ok(())
            }

            /// Option `name`'s value as text `set` reads back.
            pub fn get(&self, name: &str) -> Option<String> {
                match name {
                    $(stringify!($name) => Some(OptionValue::text(&self.$name)),)*
                    _ => None,
                }
            }
        }

        impl std::fmt::Display for Resolved {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                let parts = [$(format!("{} {}", $label, OptionValue::shown(&self.$name))),*];
                f.write_str(&parts.join(", "))
            }
        }
    };
}

plan_options! {
    /// GPU kernel family for linear layers, LayerNorms and attention; None:
    /// by adapter (subgroup on software adapters with 8-lane subgroups such
    /// as lavapipe, blocked on other software adapters, tiled on hardware GPUs).
    kernels: Option<KernelFamily> = None => KernelFamily = |v, facts| v.unwrap_or(kernels_for(facts));
        shown "kernels",
        help "GPU kernel family for linear layers, LayerNorms and attention; default by adapter (subgroup on software adapters with 8-lane subgroups such as lavapipe, blocked on other software adapters, tiled on hardware GPUs)";
    /// GPU convolution kernel; None: by adapter (subgroup on lavapipe,
    /// blocked elsewhere).
    conv: Option<ConvKernel> = None => ConvKernel = |v, facts| v.unwrap_or(conv_for(facts));
        shown "conv",
        help "GPU convolution kernel; default by adapter (subgroup on lavapipe, blocked elsewhere)";
    /// Store linear-layer weights as f16 on the GPU (arithmetic stays f32).
    /// Off by default: unmeasured on hardware, no gain on lavapipe.
    f16_weights: bool = false => bool = |v, _f| *v;
        shown "f16 weights",
        help "Store linear-layer weights as f16 on the GPU (arithmetic stays f32)";
    /// Multiply in f16 in the GPU's linear layers (`SHADER_F16`): operands
    /// rounded to f16, each vec4 dot product summed in f16, accumulated in
    /// f32 (`docs/DECISIONS.md`). Off by default: unmeasured on hardware.
    f16_arithmetic: bool = false => bool = |v, _f| *v;
        shown "f16 arithmetic",
        help "Multiply in f16 in the GPU's linear layers (needs SHADER_F16; sums stay f32; see docs/DECISIONS.md)";
    /// Write inputs through mappings of their own buffers where the device
    /// has unified memory (one copy instead of two); on by default, and
    /// only where memory is shared.
    mapped_inputs: bool = true => bool = |v, facts| *v && facts.mappable;
        shown "mapped inputs",
        help "Write inputs through mappings where the GPU shares host memory";
    /// How long one GPU run may take before it is an error.
    gpu_timeout: Duration = Duration::from_secs(120) => Duration = |v, _f| *v;
        shown "GPU timeout",
        help "Seconds one GPU run may take before it is an error";
    /// Fold each LayerNorm that feeds one linear layer into that layer
    /// (`passes::fold_norms`): two dispatches fewer per encoder block.
    fold_norms: bool = true => bool = |v, _f| *v;
        shown "fold norms",
        help "Fold each LayerNorm into the linear layer it feeds";
    /// Fuse small encoder blocks into one op (`passes::fuse_blocks`). Off by
    /// default: on lavapipe the fused kernel is slower than the block's
    /// separate kernels (`docs/PERFORMANCE.md`), and no hardware GPU has
    /// measured it yet.
    fused_blocks: bool = false => bool = |v, _f| *v;
        shown "fused blocks",
        help "Fuse small encoder blocks into one op each (slower on lavapipe)";
    /// Cut a CPU batch into parts, each a whole plan (`cpu::split`).
    cpu_split: bool = true => bool = |v, _f| *v;
        shown "CPU split",
        help "Cut a CPU batch into parts, each planned whole, that the threads share out";
    /// Run 3 × 3 stride-1 convolutions on the CPU by Winograd's minimal
    /// filtering where it is faster (`cpu::winograd::choose`: F(4×4, 3×3)
    /// or F(2×2, 3×3) per layer, 4 or 2.25 times fewer multiplies), results
    /// within rounding of the direct sum (`docs/DECISIONS.md`); on by default.
    cpu_winograd: bool = true => bool = |v, _f| *v;
        shown "CPU Winograd",
        help "Run 3×3 stride-1 convolutions on the CPU by Winograd where it is faster (F(4×4, 3×3) or F(2×2, 3×3) per layer: 4× or 2.25× fewer multiplies), results within rounding of the direct sum (docs/DECISIONS.md)";
    /// Parts per thread when a CPU batch is cut (1 to 64): idle threads
    /// take the parts a busy one has not started, so a core that another
    /// process holds costs about its share. 1 is one fixed part per thread.
    cpu_parts_per_thread: usize = 4 => usize = |v, _f| (*v).clamp(1, MAX_PARTS_PER_THREAD);
        shown "CPU parts per thread",
        help "Parts per thread of a cut CPU batch, 1 to 64 (each at least 4 samples and 20 MFLOP): more let idle threads take a busy one's share; 1 is one fixed part per thread";
}

/// The most parts per thread a CPU batch is cut into.
pub const MAX_PARTS_PER_THREAD: usize = 64;

impl PlanOptions {
    /// What is wrong with these options together, if anything.
    ///
    /// # Errors
    /// [`Error::Field`] naming the option out of its range.
    pub fn check(&self) -> Result<()> {
        if !(1..=MAX_PARTS_PER_THREAD).contains(&self.cpu_parts_per_thread) {
            return Err(Error::field(
                "PlanOptions::cpu_parts_per_thread",
                format!(
                    "must be 1 to {MAX_PARTS_PER_THREAD}, not {}",
                    self.cpu_parts_per_thread
                ),
            ));
        }
        let t = self.gpu_timeout.as_secs_f64();
        if !(t > 0.0 && t < 1e9) {
            return Err(Error::field(
                "PlanOptions::gpu_timeout",
                "must be a positive number of seconds",
            ));
        }
        Ok(())
    }
}

/// GPU kernels by adapter: software adapters with 8-lane subgroups get the
/// subgroup kernels (weights shared by `subgroupBroadcast`: 3 gathers per
/// 16 dot products instead of 8), other software adapters the
/// register-blocked ones, hardware GPUs the workgroup-tiled ones.
fn kernels_for(facts: &AdapterFacts) -> KernelFamily {
    match (facts.software, facts.subgroup8) {
        (true, true) => KernelFamily::Subgroup,
        (true, false) => KernelFamily::Blocked,
        (false, _) => KernelFamily::Tiled,
    }
}

/// The convolution kernel by adapter.
fn conv_for(facts: &AdapterFacts) -> ConvKernel {
    if facts.software && facts.subgroup8 {
        ConvKernel::Subgroup
    } else {
        ConvKernel::Blocked
    }
}

/// The facts about a device that the choices depend on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AdapterFacts {
    /// A software rasteriser (lavapipe, WARP, SwiftShader).
    pub software: bool,
    /// Subgroups are on and always exactly 8 lanes wide.
    pub subgroup8: bool,
    /// Memory the host and device share, with `MAPPABLE_PRIMARY_BUFFERS`.
    pub mappable: bool,
    /// f16 arithmetic in shaders (`SHADER_F16`).
    pub f16: bool,
}

impl AdapterFacts {
    /// The CPU backend: no adapter.
    pub const CPU: AdapterFacts = AdapterFacts {
        software: false,
        subgroup8: false,
        mappable: false,
        f16: false,
    };

    /// Memory the host and device share (lavapipe, integrated GPUs): the
    /// device is opened with `MAPPABLE_PRIMARY_BUFFERS` there.
    pub fn unified(device_type: wgpu::DeviceType) -> bool {
        matches!(
            device_type,
            wgpu::DeviceType::Cpu | wgpu::DeviceType::IntegratedGpu
        )
    }

    /// The facts of an adapter (or a device opened on it) with `features`.
    pub fn of(info: &wgpu::AdapterInfo, features: wgpu::Features) -> Self {
        AdapterFacts {
            software: info.device_type == wgpu::DeviceType::Cpu,
            subgroup8: features.contains(wgpu::Features::SUBGROUP)
                && info.subgroup_min_size == 8
                && info.subgroup_max_size == 8,
            mappable: features.contains(wgpu::Features::MAPPABLE_PRIMARY_BUFFERS)
                && Self::unified(info.device_type),
            f16: features.contains(wgpu::Features::SHADER_F16),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAVAPIPE: AdapterFacts = AdapterFacts {
        software: true,
        subgroup8: true,
        mappable: true,
        f16: true,
    };
    const DISCRETE: AdapterFacts = AdapterFacts {
        software: false,
        subgroup8: false,
        mappable: false,
        f16: true,
    };

    #[test]
    fn every_option_reads_back_what_it_was_set_to() {
        let mut o = PlanOptions::default();
        for (name, value) in [
            ("kernels", "tiled"),
            ("conv", "direct"),
            ("f16_weights", "true"),
            ("gpu_timeout", "2.5"),
            ("cpu_parts_per_thread", "7"),
        ] {
            o.set(name, value).unwrap();
            assert_eq!(o.get(name).as_deref(), Some(value), "{name}");
        }
        assert_eq!(o.kernels, Some(KernelFamily::Tiled));
        let switches: Vec<_> = PlanOptions::OPTIONS
            .iter()
            .filter(|o| o.switch)
            .map(|o| o.name)
            .collect();
        assert!(
            switches.contains(&"fused_blocks") && !switches.contains(&"kernels"),
            "{switches:?}"
        );
        assert_eq!(o.gpu_timeout, Duration::from_millis(2500));
        o.set("kernels", "auto").unwrap();
        assert_eq!(o.kernels, None);
        for info in PlanOptions::OPTIONS {
            let text = o.get(info.name).expect("every option reads back");
            o.set(info.name, &text).unwrap();
            assert!(
                !info.help.is_empty() && !info.accepts.is_empty(),
                "{}",
                info.name
            );
        }
    }

    #[test]
    fn a_refused_value_names_the_option_and_changes_nothing() {
        let mut o = PlanOptions::default();
        let e = o.set("cpu_parts_per_thread", "0").unwrap_err().to_string();
        assert!(
            e.starts_with("PlanOptions::cpu_parts_per_thread: must be 1 to 64"),
            "{e}"
        );
        assert_eq!(o.cpu_parts_per_thread, 4);
        let e = o.set("conv", "winograd").unwrap_err().to_string();
        assert!(
            e.contains("PlanOptions::conv") && e.contains("blocked|subgroup|direct"),
            "{e}"
        );
        let e = o.set("kernel", "tiled").unwrap_err().to_string();
        assert!(
            e.contains("\"kernel\" is not an option") && e.contains("kernels"),
            "{e}"
        );
    }

    #[test]
    fn the_printout_names_every_choice() {
        let text = PlanOptions::default().resolve(&LAVAPIPE).to_string();
        assert!(
            text.starts_with("kernels subgroup, conv subgroup, f16 weights off"),
            "{text}"
        );
        assert!(
            text.contains("GPU timeout 120 s") && text.ends_with("CPU parts per thread 4"),
            "{text}"
        );
    }

    #[test]
    fn defaults_follow_the_adapter() {
        let r = PlanOptions::default().resolve(&LAVAPIPE);
        assert_eq!(
            (r.kernels, r.conv, r.mapped_inputs),
            (KernelFamily::Subgroup, ConvKernel::Subgroup, true)
        );
        let r = PlanOptions::default().resolve(&DISCRETE);
        assert_eq!(
            (r.kernels, r.conv, r.mapped_inputs),
            (KernelFamily::Tiled, ConvKernel::Blocked, false)
        );
        let soft = AdapterFacts {
            subgroup8: false,
            ..LAVAPIPE
        };
        assert_eq!(
            PlanOptions::default().resolve(&soft).kernels,
            KernelFamily::Blocked
        );
    }

    #[test]
    fn a_request_overrides_the_adapter_but_not_its_abilities() {
        let opts = PlanOptions {
            kernels: Some(KernelFamily::Tiled),
            conv: Some(ConvKernel::Direct),
            mapped_inputs: true,
            ..PlanOptions::default()
        };
        let r = opts.resolve(&DISCRETE);
        assert_eq!(
            (r.kernels, r.conv),
            (KernelFamily::Tiled, ConvKernel::Direct)
        );
        // Mapping needs shared memory: asking for it does not make it so.
        assert!(!r.mapped_inputs);
        let off = PlanOptions {
            mapped_inputs: false,
            ..PlanOptions::default()
        };
        assert!(!off.resolve(&LAVAPIPE).mapped_inputs);
    }
}
