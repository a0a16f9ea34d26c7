//! What a GPU kernel is on the Rust side: its WGSL, its typed parameters,
//! its workgroup size; and what one op asks of the device (a [`Launch`]),
//! without touching wgpu, so ops stay plain data.

use std::marker::PhantomData;

use crate::error::{Error, Result};
use crate::ops::ValueId;
use crate::runtime::options::{AdapterFacts, ConvKernel, KernelFamily, Resolved};

/// A `#[repr(C)]` parameter block that is also the WGSL `struct Params` the
/// kernel reads at `@group(0) @binding(0)`. Made by [`wgsl_params!`](crate::wgsl_params), which
/// writes both from one field list.
pub trait Params: bytemuck::Pod {
    /// The WGSL declaration of this struct, named `Params`.
    const WGSL: &'static str;
}

/// Declares a kernel's parameter struct once, for Rust and for WGSL. Fields
/// are 4-byte scalars (`u32`, `i32`, `f32`), so the `#[repr(C)]` layout and
/// WGSL's uniform layout are the same by construction.
#[macro_export]
macro_rules! wgsl_params {
    ($(#[$m:meta])* pub struct $name:ident { $($(#[$fm:meta])* $field:ident : $ty:ident),* $(,)? }) => {
        $(#[$m])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name { $($(#[$fm])* pub $field: $ty),* }

        impl $crate::gpu::kernel::Params for $name {
            const WGSL: &'static str = concat!(
                "struct Params {\n",
                $("    ", stringify!($field), ": ", stringify!($ty), ",\n",)*
                "}\n"
            );
        }

        const _: () = { $(assert!(std::mem::size_of::<$ty>() == 4);)* };
    };
}

/// The untyped description of one pipeline: everything needed to compile it.
#[derive(Debug)]
pub struct KernelSource {
    /// Unique among all kernels; with the override constants, the pipeline cache key.
    pub name: &'static str,
    /// The shader file (without its `Params`, which comes from Rust).
    pub body: &'static str,
    /// The entry point.
    pub entry: &'static str,
    /// WGSL of the parameter struct.
    pub params: &'static str,
    /// `@workgroup_size(WG_X, WG_Y, WG_Z)` in the shader.
    pub workgroup: [u32; 3],
    /// Whether the shader calls the shared functions of `shaders/activation.wgsl`.
    pub activation: bool,
    /// Whether the shader's `Arith` is f16 (`enable f16`, `SHADER_F16`)
    /// rather than f32: the type its multiplications run in.
    pub f16: bool,
    /// Its bindings as the WGSL declares them, read once ([`KernelSource::declared`]).
    declared: std::sync::OnceLock<std::result::Result<Vec<Declared>, String>>,
}

const ACTIVATION: &str = include_str!("../../shaders/activation.wgsl");
const ARITH: &str = include_str!("../../shaders/arith.wgsl");

impl KernelSource {
    /// Every binding the module declares ([`declared_bindings`]), read on
    /// first use and kept: lowering and the pipeline cache both check
    /// against it.
    ///
    /// # Errors
    /// A declaration the reader does not understand.
    pub fn declared(&self) -> Result<&[Declared]> {
        self.declared
            .get_or_init(|| declared_bindings(&self.wgsl()).map_err(|e| e.to_string()))
            .as_deref()
            .map_err(|e| Error::Plan(format!("kernel `{}`: {e}", self.name)))
    }

    /// The whole module: the arithmetic type, shared functions, workgroup
    /// size, `Params`, the body.
    pub fn wgsl(&self) -> String {
        let [x, y, z] = self.workgroup;
        let arith = if self.f16 {
            "enable f16;\nalias Arith = f16;\n"
        } else {
            "alias Arith = f32;\n"
        };
        format!(
            "{arith}{ARITH}{}const WG_X: u32 = {x}u;\nconst WG_Y: u32 = {y}u;\nconst WG_Z: u32 = {z}u;\n{}\n{}",
            if self.activation { ACTIVATION } else { "" },
            self.params,
            self.body
        )
    }
}

/// A kernel whose launches must pass parameters of type `P`.
pub struct Kernel<P> {
    /// What compiles it.
    pub src: KernelSource,
    _params: PhantomData<P>,
}

impl<P: Params> Kernel<P> {
    /// A kernel of `body` (with its `Params` prepended) at `entry`.
    pub const fn new(
        name: &'static str,
        body: &'static str,
        entry: &'static str,
        workgroup: [u32; 3],
        activation: bool,
    ) -> Self {
        Kernel {
            src: KernelSource {
                name,
                body,
                entry,
                params: P::WGSL,
                workgroup,
                activation,
                f16: false,
                declared: std::sync::OnceLock::new(),
            },
            _params: PhantomData,
        }
    }

    /// The same kernel with `Arith` = f16 (it needs `SHADER_F16`).
    pub const fn in_f16(mut self) -> Self {
        self.src.f16 = true;
        self
    }
}

/// A buffer a launch binds to one of its kernel's storage variables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    /// A graph value's buffer.
    Value(ValueId),
    /// A small zeroed buffer, for optional operands the kernel does not read
    /// (a missing bias or position table).
    Zeros,
    /// The plan's scratch buffer, at least this many f32: one buffer shared
    /// by every launch that asks, so its contents last only from one launch
    /// to the next launches of the same op (an op's intermediate that no
    /// other op reads, such as the patches of a two-launch patch embedding).
    Scratch(usize),
}

/// One dispatch an op asks for.
#[derive(Debug)]
pub struct Launch {
    /// What runs.
    pub kernel: &'static KernelSource,
    /// WGSL `override` values this pipeline is specialised with.
    pub constants: Vec<(&'static str, f64)>,
    /// Its parameter block's bytes.
    pub params: Vec<u8>,
    /// Buffers by the name of the WGSL variable each is bound to; the plan
    /// matches them to the kernel's declarations ([`declared_bindings`]),
    /// so two buffers cannot trade places unnoticed.
    pub bindings: Vec<(&'static str, Binding)>,
    /// Workgroups per dimension.
    pub groups: [u32; 3],
    /// The value this kernel reads through `load_w` (linear_common.wgsl), so
    /// the plan may store it as f16 and set `W_F16` (`PlanOptions::f16_weights`).
    pub f16_weight: Option<ValueId>,
}

impl Launch {
    /// A launch of `kernel` with typed `params`.
    pub fn new<P: Params>(
        kernel: &'static Kernel<P>,
        params: P,
        bindings: Vec<(&'static str, Binding)>,
        groups: [u32; 3],
    ) -> Self {
        Launch {
            kernel: &kernel.src,
            constants: Vec::new(),
            params: bytemuck::bytes_of(&params).to_vec(),
            bindings,
            groups,
            f16_weight: None,
        }
    }

    /// Marks `w` as read through `load_w`: see [`Launch::f16_weight`].
    pub fn with_f16_weight(mut self, w: ValueId) -> Self {
        self.f16_weight = Some(w);
        self
    }

    /// Binds `to` wherever this launch binds value `from` (an op's launches
    /// built from another op's, with an intermediate moved to scratch).
    pub fn rebind(mut self, from: ValueId, to: Binding) -> Self {
        for (_, b) in &mut self.bindings {
            if *b == Binding::Value(from) {
                *b = to;
            }
        }
        self
    }

    /// Sets WGSL `override` constants.
    pub fn with_constants(mut self, constants: &[(&'static str, f64)]) -> Self {
        self.constants = constants.to_vec();
        self
    }
}

/// One storage or uniform variable a kernel declares at `@group(0)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Declared {
    /// Its `@binding(N)`.
    pub binding: u32,
    /// The variable's name.
    pub name: String,
    /// `var<uniform>` (the parameter block).
    pub uniform: bool,
    /// `var<storage, read>`: the kernel only reads it.
    pub read_only: bool,
}

/// Every `@group(0) @binding(N) var<...> name` of `wgsl`, by binding: what
/// a pipeline's explicit layout and a launch's names are checked against.
///
/// # Errors
/// A declaration this reader does not understand, quoted.
pub fn declared_bindings(wgsl: &str) -> Result<Vec<Declared>> {
    let mut out = Vec::new();
    for line in wgsl.lines().map(|l| l.split("//").next().unwrap_or("")) {
        let Some(at) = line.find("@binding(") else {
            continue;
        };
        let bad = || {
            Error::Plan(format!(
                "a binding this reader does not understand: `{}`",
                line.trim()
            ))
        };
        let rest = &line[at + "@binding(".len()..];
        let (num, rest) = rest.split_once(')').ok_or_else(bad)?;
        let binding: u32 = num.trim().parse().map_err(|_| bad())?;
        let (kind, rest) = rest
            .split_once("var<")
            .and_then(|(_, r)| r.split_once('>'))
            .ok_or_else(bad)?;
        let name = rest.split(':').next().unwrap_or("").trim();
        let kind: Vec<&str> = kind.split(',').map(str::trim).collect();
        let (uniform, read_only) = match kind.as_slice() {
            ["uniform"] => (true, true),
            ["storage", "read"] | ["storage"] => (false, true),
            ["storage", "read_write"] => (false, false),
            _ => return Err(bad()),
        };
        if name.is_empty() || out.iter().any(|d: &Declared| d.binding == binding) {
            return Err(bad());
        }
        out.push(Declared {
            binding,
            name: name.to_string(),
            uniform,
            read_only,
        });
    }
    out.sort_by_key(|d| d.binding);
    Ok(out)
}

/// What an op's GPU side may know about the device it is planned for.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    /// Linear, LayerNorm and attention kernel family.
    pub kernels: KernelFamily,
    /// A software rasteriser (lavapipe): see [`Target::check_loop_budget`].
    pub software: bool,
    /// The adapter's limit per dispatch dimension.
    pub max_workgroups_per_dim: u32,
    /// Convolution kernel family.
    pub conv: ConvKernel,
    /// Subgroups are on and always 8 lanes wide (llvmpipe on 256-bit SIMD).
    pub subgroup8: bool,
    /// Linear layers multiply in f16 ([`crate::runtime::options::PlanOptions::f16_arithmetic`]).
    pub f16_arithmetic: bool,
    /// The device has `SHADER_F16`.
    pub shader_f16: bool,
}

impl Target {
    /// The target a device with `facts` and `max_workgroups_per_dim` gets
    /// under the `options` resolved for it.
    pub fn new(facts: &AdapterFacts, options: &Resolved, max_workgroups_per_dim: u32) -> Self {
        Target {
            kernels: options.kernels,
            software: facts.software,
            max_workgroups_per_dim,
            conv: options.conv,
            subgroup8: facts.subgroup8,
            f16_arithmetic: options.f16_arithmetic,
            shader_f16: facts.f16,
        }
    }

    /// A 1-D grid of `workgroup`-wide groups covering `len` items, folded into
    /// two dimensions past the per-dimension limit (kernels index with
    /// `gid.x + gid.y * nwg.x * WG_X`).
    pub fn grid_1d(&self, len: usize, workgroup: u32) -> [u32; 3] {
        let wgs = (len as u64).div_ceil(workgroup as u64).max(1);
        let x = wgs.min(self.max_workgroups_per_dim as u64);
        [x as u32, wgs.div_ceil(x) as u32, 1]
    }

    /// lavapipe (Mesa's llvmpipe) stops any invocation after 65535 loop
    /// iterations in total, silently: refuse plans that would cross it there.
    pub fn check_loop_budget(&self, kernel: &str, trips: usize, hint: &str) -> Result<()> {
        const SOFTWARE_LOOP_LIMIT: usize = 65_535;
        if self.software && trips >= SOFTWARE_LOOP_LIMIT {
            return Err(Error::Plan(format!(
                "kernel `{kernel}` would run {trips} loop iterations per invocation; software adapters \
                 such as lavapipe stop at {SOFTWARE_LOOP_LIMIT} and return wrong results. Use {hint}, \
                 a hardware GPU, or the CPU backend (`Backend::cpu`)"
            )));
        }
        Ok(())
    }
}

/// Sizes as uniform words; the plan refuses sizes past u32 before this runs.
pub fn word(x: usize) -> u32 {
    u32::try_from(x).unwrap_or(u32::MAX)
}
