//! The device flags every command that runs a model takes, and the backends
//! they make: the one place where flags and `VITPED_*` variables become
//! [`PlanOptions`].

use std::sync::Arc;

use clap::builder::{BoolishValueParser, PossibleValue, PossibleValuesParser, TypedValueParser};
use clap::error::ErrorKind;
use clap::{Arg, ArgAction, ArgMatches};

use super::BackendArg;
use vitped::error::{Error, Result};
use vitped::gpu::AdapterRequest;
use vitped::runtime::backend::Backend;
use vitped::runtime::options::{OptionInfo, PlanOptions, PlanReport};

/// Adapter selection and plan options, shared by every command that runs a model.
#[derive(clap::Args, Clone, Debug)]
pub struct DeviceArgs {
    /// Where to run
    #[arg(long, env = "VITPED_BACKEND", value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// Pick the adapter whose name contains this (e.g. llvmpipe, nvidia)
    #[arg(long, env = "WGPU_ADAPTER_NAME")]
    pub adapter: Option<String>,
    /// How plans are made.
    #[command(flatten)]
    pub plan: PlanArgs,
}

/// How plans are made (`vitped info` prints what each adapter gets): one
/// flag per entry of [`PlanOptions::OPTIONS`], made from that table, so an
/// option declared in `options.rs` is a flag here with no edit.
#[derive(Clone, Debug, Default)]
pub struct PlanArgs {
    /// The options the flags (and their `VITPED_*` variables) ask for.
    pub options: PlanOptions,
    /// Print every plan made (backend, options, each op's kernels) to stderr.
    pub show_plan: bool,
}

impl PlanArgs {
    /// The options these flags ask for, `--show-plan`'s printer included.
    ///
    /// # Errors
    /// None today; kept a `Result` for options checked together.
    pub fn options(&self) -> Result<PlanOptions> {
        let mut options = self.options.clone();
        options.check()?;
        if self.show_plan {
            options.on_plan = Some(Arc::new(print_plan) as vitped::runtime::options::PlanHook);
        }
        Ok(options)
    }
}

/// A string clap keeps for the whole run (flags are made once, at start).
fn kept(text: String) -> &'static str {
    Box::leak(text.into_boxed_str())
}

/// The flag's value placeholder, from what the option takes.
fn value_name(o: &OptionInfo) -> &'static str {
    match o.accepts {
        _ if o.switch => "BOOL",
        "seconds" => "SECONDS",
        "a whole number" => "N",
        _ => kept(o.name.to_uppercase()),
    }
}

/// The flag for one option of the table: `--` and its name, its
/// `VITPED_*` variable (`flags::option_env`).
fn option_arg(o: &'static OptionInfo) -> Arg {
    let defaults = PlanOptions::default();
    let default = defaults.get(o.name).unwrap_or_default();
    let flag = super::flags::option_flag(o.name);
    let mut arg = Arg::new(o.name)
        .long(kept(flag.trim_start_matches("--").to_string()))
        .env(kept(super::flags::option_env(o.name)))
        .value_name(value_name(o))
        .help(o.help);
    if let Some(alias) = super::flags::option_alias(o.name) {
        arg = arg.visible_alias(alias);
    }
    if default != "auto" {
        arg = arg.default_value(kept(default));
    }
    let name = o.name;
    let check = move |text: &str| -> std::result::Result<String, String> {
        let mut probe = PlanOptions::default();
        probe.set(name, text).map_err(|e| e.to_string())?;
        Ok(text.to_string())
    };
    if o.switch {
        arg.num_args(0..=1)
            .default_missing_value("true")
            .value_parser(BoolishValueParser::new().map(|b| b.to_string()))
    } else if !o.choices.is_empty() {
        let choices = o
            .choices
            .iter()
            .map(|(name, help)| PossibleValue::new(*name).help(*help));
        arg.value_parser(PossibleValuesParser::new(choices))
    } else {
        arg.value_parser(check)
    }
}

impl clap::Args for PlanArgs {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        let cmd = PlanOptions::OPTIONS
            .iter()
            .fold(cmd, |c, o| c.arg(option_arg(o)));
        cmd.arg(
            Arg::new("show_plan")
                .long("show-plan")
                .action(ArgAction::SetTrue)
                .help("Print every plan made (backend, options, each op's kernels) to stderr"),
        )
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

impl clap::FromArgMatches for PlanArgs {
    fn from_arg_matches(m: &ArgMatches) -> std::result::Result<Self, clap::Error> {
        let mut args = PlanArgs::default();
        args.update_from_arg_matches(m)?;
        Ok(args)
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> std::result::Result<(), clap::Error> {
        for o in PlanOptions::OPTIONS {
            if let Some(text) = m.get_one::<String>(o.name) {
                self.options.set(o.name, text).map_err(|e| {
                    clap::Error::raw(
                        ErrorKind::ValueValidation,
                        format!("{}: {e}\n", super::flags::option_flag(o.name)),
                    )
                })?;
            }
        }
        self.show_plan = m.get_flag("show_plan");
        Ok(())
    }
}

/// `--show-plan`: one block per plan on stderr.
fn print_plan(r: &PlanReport) {
    let mut text = format!("plan on {}: {}\n", r.backend, r.options);
    for (i, (op, kernels)) in r.ops.iter().enumerate() {
        text.push_str(&format!("  {i:>3} {op:<16} {}\n", kernels.join(" + ")));
    }
    eprint!("{text}");
}

impl DeviceArgs {
    /// The GPU request these flags make.
    pub(super) fn request(&self) -> AdapterRequest {
        AdapterRequest {
            backend: self.backend.wgpu(),
            name: self.adapter.clone(),
        }
    }

    /// The backend's name as `Backend::named` takes it.
    fn name(&self) -> String {
        use clap::ValueEnum;
        self.backend
            .to_possible_value()
            .map_or_else(|| "auto".into(), |v| v.get_name().to_string())
    }

    /// The backend `name` with these options and adapter, its notice (why
    /// `auto` chose the CPU) said on stderr.
    fn named(&self, name: &str) -> Result<Backend> {
        let options = self.plan.options()?;
        let (backend, why) = Backend::named(name, self.adapter.as_deref(), options)?;
        if let Some(why) = why {
            eprintln!("notice: {}", super::flags::in_flags(&why.to_string()));
        }
        Ok(backend)
    }

    /// The fast CPU backend with these options.
    pub(super) fn cpu(&self) -> Result<Backend> {
        self.named("cpu")
    }

    /// A GPU backend on the requested adapter with these options.
    pub(super) fn gpu(&self) -> Result<Backend> {
        match self.backend {
            BackendArg::Vulkan | BackendArg::Metal | BackendArg::Dx12 | BackendArg::Gl => {
                self.named(&self.name())
            }
            _ => self.named("gpu"),
        }
    }

    /// The backend asked for; where a GPU is asked for and none opens, the
    /// CPU backend and a notice on stderr. With `auto` (the default), a
    /// software adapter is passed over for the CPU backend, with a notice.
    pub(super) fn gpu_or_cpu(&self) -> Result<Backend> {
        match self.backend {
            BackendArg::Cpu | BackendArg::Reference | BackendArg::Auto => self.named(&self.name()),
            _ => {
                let options = self.plan.options()?;
                let (backend, why) = Backend::gpu_or_cpu(&self.request(), options, false);
                if let Some(why) = why {
                    eprintln!("notice: {}", super::flags::in_flags(&why.to_string()));
                }
                Ok(backend)
            }
        }
    }

    /// The backends to run, in order: the GPU first where asked.
    pub(super) fn backends(&self) -> Result<Vec<Backend>> {
        Ok(match self.backend {
            BackendArg::Both => vec![self.gpu()?, self.cpu()?],
            BackendArg::Gpu => vec![self.gpu()?],
            _ => vec![self.named(&self.name())?],
        })
    }
}

/// Runs `f` on `backend`; when a GPU fails (lost, timed out, refused the
/// plan), says so and runs it again on the CPU backend, which computes the
/// same, leaving `backend` on the CPU for what follows.
pub(super) fn with_cpu_fallback<T>(
    backend: &mut Backend,
    f: impl Fn(&Backend) -> Result<T>,
) -> Result<T> {
    match f(backend) {
        Err(e) if backend.is_gpu() => {
            eprintln!("notice: the GPU failed: {e}\nnotice: running the CPU backend instead");
            *backend = Backend::cpu().with_options(backend.options.clone());
            f(backend)
        }
        r => r,
    }
}

/// `--batch` between 1 and `limits::MAX_BATCH`.
pub(super) fn check_batch(batch: usize) -> Result<usize> {
    if batch == 0 {
        return Err(Error::field("--batch", "must be at least 1"));
    }
    vitped::io::limits::at_most(batch, vitped::io::limits::MAX_BATCH, "--batch")
        .map_err(|m| Error::field("--batch", m))
}
