use super::{Need, OpInfo, ValueId};

/// One contiguous run copied per group: `y[g·out_width + dst_offset + j] =
/// src[g·src_stride + src_offset + j]` for `j < len`. A `src_stride` of 0
/// broadcasts one vector (a CLS token) to every group.
#[derive(Clone, Debug, PartialEq)]
pub struct CopyPart {
    pub src: ValueId,
    pub src_stride: usize,
    pub src_offset: usize,
    pub len: usize,
    pub dst_offset: usize,
}

/// Strided copies into `y [groups, out_width]`: concatenation along the
/// token or the feature axis, prepending a CLS token, selecting a token.
#[derive(Clone, Debug, PartialEq)]
pub struct Concat {
    pub parts: Vec<CopyPart>,
    pub y: ValueId,
    pub groups: usize,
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
