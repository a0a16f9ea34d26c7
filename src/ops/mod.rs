//! The op set: one struct per op, plain data over value ids. Every op is
//! listed once, in [`for_each_op!`](crate::for_each_op); the enum [`Op`], the CPU backend's
//! dispatch (`crate::cpu`) and the GPU backend's (`crate::gpu::kernels`) are
//! all generated from that list, as is the reference backend's
//! (`crate::reference`), so a new op cannot be missing from one of them.

mod add;
mod add_positions;
mod attention;
mod concat;
mod conv2d;
mod crop_resize;
mod encoder_block;
mod feature_tokens;
mod layer_norm;
mod linear;
mod lstm_recurrent;
mod mean_pool;
mod patch_embed;
mod patchify;
mod pool_resize;
mod softmax;
mod unary;

pub use add::Add;
pub use add_positions::{sinusoidal, sinusoidal_table, AddPositions};
pub use attention::Attention;
pub use concat::{Concat, CopyPart};
pub use conv2d::{Conv2d, ConvActivation};
pub use crop_resize::{CropResize, CropRow, CROP_ROW};
pub use encoder_block::{EncoderBlock, FUSED_BLOCK_FLOATS, FUSED_BLOCK_LANES, FUSED_BLOCK_TRIPS};
pub use feature_tokens::FeatureTokens;
pub use layer_norm::LayerNorm;
pub use linear::{Activation, Folded, Linear, RowNorm};
pub use lstm_recurrent::LstmRecurrent;
pub use mean_pool::MeanPool;
pub use patch_embed::PatchEmbed;
pub use patchify::Patchify;
pub use pool_resize::{bilinear_taps, nearest_tap, MaxPool2d, Resize2d, ResizeMode};
pub use softmax::Softmax;
pub use unary::{Unary, UnaryFn};

/// Index of a value in a [`crate::graph::Graph`].
pub type ValueId = usize;

/// How many elements an op needs a value to hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Need {
    /// Exactly this many.
    Exactly(ValueId, usize),
    /// Strided reads (concatenation parts) touch a prefix of their source.
    AtLeast(ValueId, usize),
}

impl Need {
    /// The value needed.
    pub fn id(self) -> ValueId {
        match self {
            Need::Exactly(id, _) | Need::AtLeast(id, _) => id,
        }
    }
}

/// What every op must say about itself; the graph checks `reads` and
/// `output` against its values when the op is pushed.
pub trait OpInfo {
    /// Short name, as used in messages and benchmarks.
    fn name(&self) -> &'static str;
    /// Every value the op reads, with the length it needs.
    fn reads(&self) -> Vec<Need>;
    /// The value the op writes and its length.
    fn output(&self) -> (ValueId, usize);
    /// Floating-point operations (a multiply-add counts 2).
    fn flops(&self) -> u64;
    /// What is wrong with the op's own parameters (beyond operand sizes), if anything.
    fn check(&self) -> std::result::Result<(), String> {
        Ok(())
    }
    /// Bytes read and written, assuming each operand is touched once.
    fn bytes(&self) -> u64 {
        let read: usize = self
            .reads()
            .iter()
            .map(|n| match *n {
                Need::Exactly(_, l) | Need::AtLeast(_, l) => l,
            })
            .sum();
        4 * (read + self.output().1) as u64
    }
}

/// Calls `$m!` with every op of the set, as `Variant(Type)` pairs. The one
/// list of ops: adding an op means adding it here.
#[macro_export]
macro_rules! for_each_op {
    ($m:ident) => {
        $m! {
            Linear(Linear),
            Attention(Attention),
            LayerNorm(LayerNorm),
            Unary(Unary),
            Add(Add),
            AddPositions(AddPositions),
            Patchify(Patchify),
            PatchEmbed(PatchEmbed),
            FeatureTokens(FeatureTokens),
            MeanPool(MeanPool),
            Concat(Concat),
            LstmRecurrent(LstmRecurrent),
            CropResize(CropResize),
            Conv2d(Conv2d),
            MaxPool2d(MaxPool2d),
            Resize2d(Resize2d),
            Softmax(Softmax),
            EncoderBlock(EncoderBlock),
        }
    };
}

macro_rules! define_op_enum {
    ($($variant:ident($ty:ident)),* $(,)?) => {
        /// One op of a graph.
        #[derive(Clone, Debug, PartialEq)]
        pub enum Op {
            $(#[doc = concat!("See [`", stringify!($ty), "`].")] $variant($ty)),*
        }

        $(impl From<$ty> for Op {
            fn from(op: $ty) -> Op {
                Op::$variant(op)
            }
        })*

        impl OpInfo for Op {
            fn name(&self) -> &'static str {
                match self { $(Op::$variant(o) => o.name()),* }
            }
            fn reads(&self) -> Vec<Need> {
                match self { $(Op::$variant(o) => o.reads()),* }
            }
            fn output(&self) -> (ValueId, usize) {
                match self { $(Op::$variant(o) => o.output()),* }
            }
            fn flops(&self) -> u64 {
                match self { $(Op::$variant(o) => o.flops()),* }
            }
            fn check(&self) -> std::result::Result<(), String> {
                match self { $(Op::$variant(o) => o.check()),* }
            }
            fn bytes(&self) -> u64 {
                match self { $(Op::$variant(o) => o.bytes()),* }
            }
        }
    };
}

for_each_op!(define_op_enum);

impl Op {
    /// The ids of the values the op reads.
    pub fn inputs(&self) -> Vec<ValueId> {
        self.reads().into_iter().map(Need::id).collect()
    }

    /// The id of the value the op writes.
    pub fn output_id(&self) -> ValueId {
        self.output().0
    }
}

/// `a * b * ...` as u64 for FLOP counts (sizes are bounded at config time).
pub(crate) fn product(dims: &[usize]) -> u64 {
    dims.iter().map(|&d| d as u64).product()
}
