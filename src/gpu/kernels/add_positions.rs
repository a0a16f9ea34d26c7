use super::GpuOp;
use crate::error::Result;
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::AddPositions;

crate::wgsl_params! {
    pub struct AddPositionsParams { len: u32, tokens: u32, width: u32, has_table: u32 }
}

static ADD_POSITIONS: Kernel<AddPositionsParams> = Kernel::new(
    "add_positions",
    include_str!("../../../shaders/add_positions.wgsl"),
    "main",
    [64, 1, 1],
    false,
);

impl GpuOp for AddPositions {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&ADD_POSITIONS.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let len = self.len();
        let params = AddPositionsParams {
            len: word(len),
            tokens: word(self.tokens),
            width: word(self.width),
            has_table: u32::from(self.table.is_some()),
        };
        let table = self.table.map_or(Binding::Zeros, Binding::Value);
        let bindings = vec![
            ("x", Binding::Value(self.x)),
            ("table", table),
            ("y", Binding::Value(self.y)),
        ];
        let grid = target.grid_1d(len, ADD_POSITIONS.src.workgroup[0]);
        Ok(vec![Launch::new(&ADD_POSITIONS, params, bindings, grid)])
    }
}
