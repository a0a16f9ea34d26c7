//! The presets shipped in `weights/configs/`, and plausible synthetic inputs
//! for any model (benchmarks and tests).

use std::collections::BTreeMap;

use super::Model;
use crate::io::tensor::Tensor;
use crate::rng::Rng;

/// The presets shipped in weights/configs/.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "bbox-only",
        include_str!("../../weights/configs/bbox-only.json"),
    ),
    (
        "nonvisual",
        include_str!("../../weights/configs/nonvisual.json"),
    ),
    (
        "small-multimodal",
        include_str!("../../weights/configs/small-multimodal.json"),
    ),
    (
        "spatiotemporal-224",
        include_str!("../../weights/configs/spatiotemporal-224.json"),
    ),
    (
        "ensemble-3",
        include_str!("../../weights/configs/ensemble-3.json"),
    ),
];

/// Plausible inputs for a model: boxes that drift, frames in [0, 1].
pub fn synthetic_inputs(model: &Model, samples: usize, seed: u64) -> BTreeMap<String, Tensor> {
    let mut rng = Rng::new(seed);
    model
        .inputs()
        .into_iter()
        .map(|(name, shape)| {
            let mut full = vec![samples];
            full.extend(&shape);
            let n: usize = full.iter().product();
            let visual = shape.len() == 4;
            let data = (0..n)
                .map(|_| {
                    if visual {
                        rng.unit()
                    } else {
                        rng.uniform(20.0)
                    }
                })
                .collect();
            (name, Tensor::new(full, data))
        })
        .collect()
}
