//! Lowering is a pure step: graph + options → launches, with the kernel each
//! op runs. These tests choose kernels for adapters that are not here (a
//! discrete GPU, a software adapter without subgroups) and touch no device.

use vitped::gpu::kernel::Target;
use vitped::gpu::lower::lower;
use vitped::options::{AdapterFacts, KernelFamily, PlanOptions};
use vitped::Model;

const LAVAPIPE: AdapterFacts = AdapterFacts {
    software: true,
    subgroup8: true,
    mappable: true,
};
const DISCRETE: AdapterFacts = AdapterFacts {
    software: false,
    subgroup8: false,
    mappable: false,
};

/// The kernels of every op of `config` at `batch` on `facts` with `options`.
fn kernels(config: &str, batch: usize, facts: &AdapterFacts, options: PlanOptions) -> Vec<String> {
    let m = Model::init(config, 1).unwrap();
    let resolved = options.resolve(facts);
    let graph = vitped::passes::apply(&m.graph(batch).unwrap(), &resolved).into_owned();
    let prob = graph.outputs["probability"];
    let target = Target::new(facts, &resolved, 65_535);
    let lowered = lower(&graph, &[prob], &target, resolved.f16_weights).unwrap();
    assert_eq!(lowered.launches.len(), lowered.op_of.len());
    lowered
        .kernels(graph.ops.len())
        .into_iter()
        .flatten()
        .map(str::to_string)
        .collect()
}

const SMALL: &str = include_str!("../weights/configs/small-multimodal.json");
const BBOX: &str = include_str!("../weights/configs/bbox-only.json");

#[test]
fn each_adapter_gets_its_family() {
    let soft = kernels(SMALL, 2, &LAVAPIPE, PlanOptions::default());
    assert!(
        soft.iter().any(|k| k.starts_with("linear_subgroup")),
        "{soft:?}"
    );
    assert!(
        soft.iter().any(|k| k.starts_with("attention_subgroup")),
        "{soft:?}"
    );
    let hard = kernels(SMALL, 2, &DISCRETE, PlanOptions::default());
    assert!(hard.iter().any(|k| k == "linear_tiled"), "{hard:?}");
    assert!(!hard.iter().any(|k| k.contains("subgroup")), "{hard:?}");
}

#[test]
fn a_requested_family_overrides_the_adapter() {
    let opts = PlanOptions {
        kernels: Some(KernelFamily::Blocked),
        ..PlanOptions::default()
    };
    let k = kernels(SMALL, 2, &DISCRETE, opts);
    assert!(k.iter().any(|k| k == "linear_blocked"), "{k:?}");
    assert!(!k.iter().any(|k| k == "linear_tiled"), "{k:?}");
}

#[test]
fn passes_change_what_is_lowered() {
    let plain = PlanOptions {
        fold_norms: false,
        ..PlanOptions::default()
    };
    // lavapipe's kernels standardise folded rows in the same pass (the tiled
    // ones standardise into scratch first, a LayerNorm launch of their own).
    let unfolded = kernels(BBOX, 1, &LAVAPIPE, plain.clone());
    let folded = kernels(BBOX, 1, &LAVAPIPE, PlanOptions::default());
    let norms = |k: &[String]| k.iter().filter(|k| k.starts_with("layer_norm")).count();
    // bbox-only: 2 encoder blocks, each with two LayerNorms that fold.
    assert_eq!(
        norms(&unfolded),
        norms(&folded) + 4,
        "{unfolded:?}\n{folded:?}"
    );
    let fused = PlanOptions {
        fused_blocks: true,
        ..plain
    };
    let k = kernels(BBOX, 1, &DISCRETE, fused);
    assert_eq!(
        k.iter().filter(|k| k.starts_with("encoder_block")).count(),
        2,
        "{k:?}"
    );
}

#[test]
fn f16_weights_mark_only_linear_weights() {
    let m = Model::init(SMALL, 1).unwrap();
    let opts = PlanOptions {
        f16_weights: true,
        ..PlanOptions::default()
    }
    .resolve(&DISCRETE);
    let graph = vitped::passes::apply(&m.graph(1).unwrap(), &opts).into_owned();
    let prob = graph.outputs["probability"];
    let lowered = lower(
        &graph,
        &[prob],
        &Target::new(&DISCRETE, &opts, 65_535),
        true,
    )
    .unwrap();
    assert!(!lowered.f16.is_empty());
    for id in &lowered.f16 {
        let name = &graph.values[*id].name;
        assert!(name.ends_with(".weight"), "{name} stored as f16");
    }
    for l in &lowered.launches {
        let half = l.constants.iter().any(|(k, _)| *k == "W_F16");
        assert_eq!(half, l.f16_weight.is_some_and(|w| lowered.f16.contains(&w)));
    }
}
