use super::GpuOp;
use crate::error::{Error, Result};
use crate::gpu::kernel::{word, Binding, Kernel, KernelSource, Launch, Target};
use crate::ops::LstmRecurrent;

crate::wgsl_params! {
    pub struct LstmParams { steps: u32, hidden: u32 }
}

/// One workgroup per sequence.
static LSTM: Kernel<LstmParams> = Kernel::new(
    "lstm_recurrent",
    include_str!("../../../shaders/lstm_recurrent.wgsl"),
    "main",
    [256, 1, 1],
    true,
);

/// The shader's `MAX_HIDDEN`: its state lives in workgroup memory.
const MAX_HIDDEN: usize = 1024;

impl GpuOp for LstmRecurrent {
    fn kernels() -> Vec<&'static KernelSource> {
        vec![&LSTM.src]
    }

    fn launches(&self, target: &Target) -> Result<Vec<Launch>> {
        let h = self.hidden;
        if h > MAX_HIDDEN {
            return Err(Error::Plan(format!(
                "LSTM hidden size {h} is over the GPU kernel's {MAX_HIDDEN}"
            )));
        }
        let wg = LSTM.src.workgroup[0] as usize;
        let trips = self.steps * h.div_ceil(wg) * (h + 1) + 2;
        target.check_loop_budget(
            "lstm_recurrent",
            trips,
            "a shorter sequence or a smaller hidden size",
        )?;
        let params = LstmParams {
            steps: word(self.steps),
            hidden: word(h),
        };
        let bindings = vec![
            ("xproj", Binding::Value(self.xproj)),
            ("w_hh", Binding::Value(self.w_hh)),
            ("y", Binding::Value(self.y)),
        ];
        Ok(vec![Launch::new(
            &LSTM,
            params,
            bindings,
            [word(self.batch), 1, 1],
        )])
    }
}
