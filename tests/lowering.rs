//! Lowering is a pure step: graph + options → launches, with the kernel each
//! op runs. These tests choose kernels for adapters that are not here (a
//! discrete GPU, a software adapter without subgroups) and touch no device.

use vitped::gpu::kernel::Target;
use vitped::gpu::lower::lower;
use vitped::runtime::options::{AdapterFacts, KernelFamily, PlanOptions};
use vitped::Model;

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

/// Every kernel declares its parameter block at `@binding(0)` and storage
/// buffers after it, in a form the layout reader understands.
#[test]
fn every_kernel_declares_its_bindings() {
    use vitped::gpu::kernel::declared_bindings;
    for k in vitped::gpu::kernels::all_kernels() {
        let d = declared_bindings(&k.wgsl()).unwrap_or_else(|e| panic!("{}: {e}", k.name));
        assert!(d[0].binding == 0 && d[0].uniform, "{}: {d:?}", k.name);
        assert!(d[1..].iter().all(|b| !b.uniform), "{}: {d:?}", k.name);
        assert!(d.iter().any(|b| !b.read_only), "{} writes nothing", k.name);
    }
}

/// Buffers are bound by the name of the WGSL variable: their order in a
/// launch does not matter, and a launch that names a variable its kernel
/// lacks, leaves one out, or writes into a constant is refused, naming it.
#[test]
fn bindings_are_matched_by_name() {
    use vitped::gpu::kernel::{Binding, Launch};
    use vitped::gpu::lower::bind_by_name;
    let m = Model::init(BBOX, 1).unwrap();
    let graph = m.graph(1).unwrap();
    let resolved = PlanOptions::default().resolve(&DISCRETE);
    let target = Target::new(&DISCRETE, &resolved, 65_535);
    let prob = graph.outputs["probability"];
    let mut lowered = lower(&graph, &[prob], &target, false).unwrap();
    let i = lowered
        .launches
        .iter()
        .position(|l| l.kernel.name == "linear_tiled")
        .unwrap();
    let l: &mut Launch = &mut lowered.launches[i];
    let want = bind_by_name(&graph, l).unwrap();
    l.bindings.reverse();
    assert_eq!(bind_by_name(&graph, l).unwrap(), want);

    let named = |l: &Launch, n: &str| l.bindings.iter().position(|(k, _)| *k == n).unwrap();
    let (x, w, y) = (named(l, "x"), named(l, "w"), named(l, "y"));
    let mut typo = l.bindings.clone();
    typo[x].0 = "input";
    let e = bind_by_name(
        &graph,
        &Launch {
            bindings: typo,
            ..clone(l)
        },
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("`input`") && e.to_string().contains("residual"),
        "{e}"
    );

    let mut missing = l.bindings.clone();
    missing.remove(w);
    let e = bind_by_name(
        &graph,
        &Launch {
            bindings: missing,
            ..clone(l)
        },
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("`w`") && e.to_string().contains("not bound"),
        "{e}"
    );

    // The output and the weight trading buffers: the weight is a constant.
    let mut swapped = l.bindings.clone();
    let (bw, by) = (swapped[w].1, swapped[y].1);
    swapped[w].1 = by;
    swapped[y].1 = bw;
    assert!(matches!(bw, Binding::Value(_)));
    let e = bind_by_name(
        &graph,
        &Launch {
            bindings: swapped,
            ..clone(l)
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("`y` is written"), "{e}");
}

/// A launch with the same kernel, groups and parameters.
fn clone(l: &vitped::gpu::kernel::Launch) -> vitped::gpu::kernel::Launch {
    vitped::gpu::kernel::Launch {
        kernel: l.kernel,
        constants: l.constants.clone(),
        params: l.params.clone(),
        bindings: l.bindings.clone(),
        groups: l.groups,
        f16_weight: l.f16_weight,
    }
}

/// The detector's convolutions lower on both kinds of adapter too.
#[test]
fn the_detector_lowers_everywhere() {
    let det =
        vitped::perception::detector::Detector::load("weights/nanodet-g-416.safetensors".as_ref())
            .unwrap();
    let g = det.graph(1, [576, 768]).unwrap().graph;
    for facts in [LAVAPIPE, DISCRETE] {
        let r = PlanOptions::default().resolve(&facts);
        let lowered = lower(&g, &[], &Target::new(&facts, &r, 65_535), false).unwrap();
        let k = lowered.kernels(g.ops.len());
        let conv = if facts.subgroup8 {
            "conv2d_subgroup"
        } else {
            "conv2d_blocked"
        };
        assert!(k.iter().flatten().any(|n| *n == conv), "{k:?}");
    }
}

/// f16 arithmetic runs every linear layer whose K allows vec4 loads in its
/// family's f16 twin, and nothing else; a device without `SHADER_F16` is
/// refused with the reason instead of compiling shaders it cannot run.
#[test]
fn f16_arithmetic_runs_the_linear_twins_where_the_device_has_shader_f16() {
    let opts = || PlanOptions {
        f16_arithmetic: true,
        ..PlanOptions::default()
    };
    for facts in [LAVAPIPE, DISCRETE] {
        let plain = kernels(SMALL, 2, &facts, PlanOptions::default());
        let half = kernels(SMALL, 2, &facts, opts());
        assert_eq!(plain.len(), half.len());
        for (p, h) in plain.iter().zip(&half) {
            let twin = p.starts_with("linear_") && p != "linear_small";
            let want = if twin { format!("{p}_f16") } else { p.clone() };
            assert_eq!(*h, want, "{facts:?}");
        }
        assert!(half.iter().any(|k| k.ends_with("_f16")), "{half:?}");
    }
    let m = Model::init(SMALL, 1).unwrap();
    let no_f16 = AdapterFacts {
        f16: false,
        ..DISCRETE
    };
    let resolved = opts().resolve(&no_f16);
    let graph = m.graph(1).unwrap();
    let prob = graph.outputs["probability"];
    let target = Target::new(&no_f16, &resolved, 65_535);
    let Err(err) = lower(&graph, &[prob], &target, false) else {
        panic!("lowered without SHADER_F16");
    };
    assert!(err.to_string().contains("SHADER_F16"), "{err}");
}
