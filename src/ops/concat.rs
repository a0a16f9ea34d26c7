use super::{Need, OpInfo, ValueId};

/// One contiguous run copied per group: `y[g·out_width + dst_offset + j] =
/// src[g·src_stride + src_offset + j]` for `j < len`. A `src_stride` of 0
/// broadcasts one vector (a CLS token) to every group.
#[derive(Clone, Debug, PartialEq)]
pub struct CopyPart {
    /// The value copied from.
    pub src: ValueId,
    /// Elements between groups in `src` (0: broadcast).
    pub src_stride: usize,
    /// Start within a group of `src`.
    pub src_offset: usize,
    /// Elements copied per group.
    pub len: usize,
    /// Start within a group of the output.
    pub dst_offset: usize,
}

/// Strided copies into `y [groups, out_width]`: concatenation along the
/// token or the feature axis, prepending a CLS token, selecting a token.
#[derive(Clone, Debug, PartialEq)]
pub struct Concat {
    /// Copies, applied in order.
    pub parts: Vec<CopyPart>,
    /// Output `[groups, out_width]`.
    pub y: ValueId,
    /// Groups (rows) of the output.
    pub groups: usize,
    /// Elements per output group.
    pub out_width: usize,
}

impl OpInfo for Concat {
    fn name(&self) -> &'static str {
        "concat"
    }
    fn reads(&self) -> Vec<Need> {
        self.parts
            .iter()
            .map(|p| {
                let last = self.groups.saturating_sub(1) * p.src_stride;
                Need::AtLeast(p.src, last + p.src_offset + p.len)
            })
            .collect()
    }
    fn output(&self) -> (ValueId, usize) {
        (self.y, self.groups * self.out_width)
    }
    fn flops(&self) -> u64 {
        0
    }
}
