//! Seeded random models for every config option and fusion: the GPU and CPU
//! backends agree (probabilities within 1e-4, logits within 1e-3 relative),
//! batches do not mix samples, and causal streams do not look ahead.

mod common;

use std::collections::BTreeMap;

use common::{assert_close, gpu};
use vitped::io::tensor::Tensor;
use vitped::model::presets::synthetic_inputs;
use vitped::{Backend, Model, Session};

fn nv(name: &str, extra: &str) -> String {
    format!(
        r#"{{ "kind": "nonvisual", "name": "{name}", "features": ["bbox", "center", "speed"], "d_model": 16, "heads": 2, "layers": 2, "mlp_dim": 24 {extra} }}"#
    )
}

fn vv(name: &str, extra: &str) -> String {
    format!(
        r#"{{ "kind": "vivit", "name": "{name}", "input": "local_context", "image_size": [32, 24], "tubelet": [2, 8, 8], "d_model": 16, "heads": 2, "mlp_dim": 20, "layers": 1 {extra} }}"#
    )
}

fn model(streams: &[String], fusion: &str, top: &str) -> String {
    format!(
        r#"{{ "format": "vitped-1", "frames": 4 {top}, "streams": [{}], "fusion": {fusion} }}"#,
        streams.join(",")
    )
}

const GAP: &str = r#"{ "kind": "gap" }"#;

/// The ViViT streams' spatio-temporal architecture.
const ST: &str = r#", "arch": "spatiotemporal""#;
/// The ViViT streams' factorised architecture, with one temporal layer.
const FA: &str = r#", "arch": "factorised", "temporal_layers": 1"#;

/// Every option of MODEL.md, each at least once.
fn cases() -> Vec<(&'static str, String)> {
    [nonvisual_cases(), vivit_cases(), fusion_cases()].concat()
}

/// The one-stream non-visual cases: tokenizers, pooling, positions, causality.
fn nonvisual_cases() -> Vec<(&'static str, String)> {
    vec![
        ("nv linear sinusoidal mean", model(&[nv("a", "")], GAP, "")),
        (
            "nv ft learned cls gelu_both tanh",
            model(
                &[nv(
                    "a",
                    r#", "tokenizer": "ft", "pos_encoding": "learned", "pool": "cls", "mlp": "gelu_both""#,
                )],
                r#"{ "kind": "concat_ffn", "hidden": [8] }"#,
                r#", "gelu": "tanh""#,
            ),
        ),
        (
            "nv causal last none-pos raw onehot",
            model(
                &[nv(
                    "a",
                    r#", "causal": true, "pool": "last", "pos_encoding": "none", "normalize": false, "speed_encoding": "onehot""#,
                )],
                r#"{ "kind": "concat_ffn", "hidden": [] }"#,
                r#", "norm_eps": 1e-5"#,
            ),
        ),
        (
            "nv cls mean causal",
            model(&[nv("a", r#", "cls": true, "causal": true"#)], GAP, ""),
        ),
    ]
}

/// The one-stream ViViT cases: both architectures, with and without a CLS token.
fn vivit_cases() -> Vec<(&'static str, String)> {
    vec![
        (
            "vivit spatiotemporal learned",
            model(&[vv("v", ST)], GAP, ""),
        ),
        (
            "vivit spatiotemporal cls sinusoidal gelu_both",
            model(
                &[vv(
                    "v",
                    &format!(
                        r#"{ST}, "cls": true, "pool": "cls", "pos_encoding": "sinusoidal", "mlp": "gelu_both""#
                    ),
                )],
                GAP.replace("gap", "concat_ffn").as_str(),
                "",
            ),
        ),
        ("vivit factorised mean", model(&[vv("v", FA)], GAP, "")),
        (
            "vivit factorised cls sinusoidal",
            model(
                &[vv(
                    "v",
                    &format!(r#"{FA}, "cls": true, "pool": "cls", "pos_encoding": "sinusoidal""#),
                )],
                r#"{ "kind": "concat_ffn", "hidden": [12, 6] }"#,
                "",
            ),
        ),
    ]
}

/// The two-stream cases, one per fusion kind, and an ensemble.
fn fusion_cases() -> Vec<(&'static str, String)> {
    vec![
        (
            "concat_ffn two streams",
            model(
                &[nv("a", ""), vv("v", FA)],
                r#"{ "kind": "concat_ffn", "hidden": [16, 8] }"#,
                "",
            ),
        ),
        (
            "gap two streams",
            model(&[nv("a", ""), vv("v", ST)], GAP, ""),
        ),
        (
            "transformer fusion",
            model(
                &[
                    nv("a", r#", "pool": "none", "cls": true"#),
                    vv("v", &format!(r#"{FA}, "pool": "none""#)),
                ],
                r#"{ "kind": "transformer", "d_model": 12, "heads": 3, "layers": 2, "mlp_dim": 16 }"#,
                "",
            ),
        ),
        (
            "lstm fusion",
            model(
                &[
                    nv("a", r#", "pool": "none""#),
                    vv("v", &format!(r#"{ST}, "pool": "none""#)),
                ],
                r#"{ "kind": "lstm", "proj_dim": 10, "hidden_size": 9 }"#,
                "",
            ),
        ),
        (
            "ensemble",
            format!(
                r#"{{ "format": "vitped-1", "ensemble": [ {{ "frames": 4, "streams": [{}], "fusion": {GAP} }}, {{ "frames": 4, "streams": [{}], "fusion": {{ "kind": "concat_ffn" }} }}, {{ "frames": 4, "streams": [{}, {}], "fusion": {GAP} }} ] }}"#,
                nv("a", ""),
                nv("a", r#", "cls": true, "pool": "cls", "d_model": 8"#),
                nv("a", ""),
                vv("v", ST)
            ),
        ),
    ]
}

fn predict(
    m: &Model,
    backend: &Backend,
    batch: usize,
    inputs: &BTreeMap<String, Tensor>,
    taps: &[&str],
) -> vitped::Prediction {
    Session::new(m, backend, batch, taps)
        .expect("plan")
        .predict(inputs)
        .expect("predict")
}

/// `got`'s probabilities and logits against the reference's.
fn assert_agrees(what: &str, got: &vitped::Prediction, reference: &vitped::Prediction) {
    assert_close(
        &got.probability,
        &reference.probability,
        1e-4,
        &format!("{what}: probability"),
    );
    let (gl, rl) = (&got.taps["logit"].data, &reference.taps["logit"].data);
    for (a, b) in gl.iter().zip(rl) {
        assert!(
            (a - b).abs() <= 1e-3 * b.abs().max(1e-2),
            "{what}: logit {a}, reference {b}"
        );
    }
}

#[test]
fn gpu_and_fast_cpu_agree_with_the_reference_on_every_option() {
    let g = Backend::gpu(gpu());
    for (i, (what, json)) in cases().into_iter().enumerate() {
        let m = Model::init(&json, i as u64).unwrap_or_else(|e| panic!("{what}: {e}"));
        let inputs = synthetic_inputs(&m, 3, 7);
        let r = predict(&m, &Backend::reference(), 3, &inputs, &["logit"]);
        let c = predict(&m, &Backend::cpu(), 3, &inputs, &["logit"]);
        let p = predict(&m, &g, 3, &inputs, &["logit"]);
        assert_agrees(&format!("{what} (fast CPU)"), &c, &r);
        assert_agrees(&format!("{what} (GPU)"), &p, &r);
        assert!(
            r.probability
                .iter()
                .all(|p| p.is_finite() && *p > 0.0 && *p < 1.0),
            "{what}: {:?}",
            r.probability
        );
    }
}

/// The CPU session cuts a batch into parts (`cpu::split`), one per thread
/// for these small models:
/// every option's probabilities and taps equal the batch planned whole.
#[test]
fn a_batch_cut_into_parts_equals_the_whole() {
    assert!(
        rayon::current_num_threads() >= 2,
        "the split needs two threads"
    );
    for (what, json) in cases() {
        let m = Model::init(&json, 5).unwrap();
        // These models are too small for more parts than threads.
        let t = rayon::current_num_threads();
        for batch in [2, 7, 33] {
            let inputs = synthetic_inputs(&m, batch, 13);
            let taps = ["logit"];
            let mut split = Session::new(&m, &Backend::cpu(), batch, &taps).unwrap();
            assert_eq!(
                split.parts(),
                t.min(batch),
                "{what}, batch {batch}: not cut so"
            );
            let parts = split.predict(&inputs).unwrap();
            let whole =
                Session::from_graph(&m.graph(batch).unwrap(), &Backend::cpu(), batch, &taps)
                    .unwrap()
                    .predict(&inputs)
                    .unwrap();
            assert_close(
                &parts.probability,
                &whole.probability,
                1e-6,
                &format!("{what}, batch {batch}"),
            );
            assert_close(
                &parts.taps["logit"].data,
                &whole.taps["logit"].data,
                1e-5,
                &format!("{what}, batch {batch}: logit"),
            );
        }
    }
}

/// A model with enough work per sample (small-multimodal, 0.27 GFLOP) is
/// cut into more parts than threads, four a thread of two samples each,
/// and still equals the batch planned whole.
#[test]
fn a_heavy_batch_cut_into_more_parts_than_threads_equals_the_whole() {
    let m = Model::init(include_str!("../weights/configs/small-multimodal.json"), 2).unwrap();
    let batch = 16;
    let inputs = synthetic_inputs(&m, batch, 5);
    let mut split = Session::new(&m, &Backend::cpu(), batch, &[]).unwrap();
    if rayon::current_num_threads() == 2 {
        assert_eq!(split.parts(), 8);
    }
    let parts = split.predict(&inputs).unwrap();
    let whole = Session::from_graph(&m.graph(batch).unwrap(), &Backend::cpu(), batch, &[])
        .unwrap()
        .predict(&inputs)
        .unwrap();
    assert_close(
        &parts.probability,
        &whole.probability,
        1e-6,
        "small-multimodal, 8 parts",
    );
}

#[test]
fn samples_do_not_mix_in_a_batch() {
    let g = Backend::gpu(gpu());
    for (what, json) in cases() {
        let m = Model::init(&json, 3).unwrap();
        let inputs = synthetic_inputs(&m, 7, 11);
        for backend in [&Backend::cpu(), &g] {
            let all = predict(&m, backend, 7, &inputs, &[]).probability;
            for i in [0usize, 4, 6] {
                let one: BTreeMap<String, Tensor> = inputs
                    .iter()
                    .map(|(k, t)| {
                        let per = t.len() / 7;
                        let mut shape = t.shape.clone();
                        shape[0] = 1;
                        (
                            k.clone(),
                            Tensor::new(shape, t.data[i * per..(i + 1) * per].to_vec()),
                        )
                    })
                    .collect();
                let alone = predict(&m, backend, 1, &one, &[]).probability[0];
                assert!(
                    (alone - all[i]).abs() <= 1e-5,
                    "{what} on {}: sample {i} alone {alone}, in batch {}",
                    backend.name(),
                    all[i]
                );
            }
        }
    }
}

#[test]
fn causal_tokens_do_not_see_later_frames() {
    let json = model(
        &[nv("a", r#", "causal": true, "pool": "last""#)],
        r#"{ "kind": "concat_ffn", "hidden": [] }"#,
        "",
    );
    let m = Model::init(&json, 5).unwrap();
    let inputs = synthetic_inputs(&m, 2, 1);
    let mut changed = inputs.clone();
    let t = changed.get_mut("a").unwrap();
    let (steps, f) = (t.shape[1], t.shape[2]);
    for b in 0..2 {
        for c in 0..f {
            t.data[(b * steps + steps - 1) * f + c] += 5.0;
        }
    }
    for backend in [Backend::cpu(), Backend::gpu(gpu())] {
        let before =
            &predict(&m, &backend, 2, &inputs, &["streams.a.tokens"]).taps["streams.a.tokens"];
        let after =
            &predict(&m, &backend, 2, &changed, &["streams.a.tokens"]).taps["streams.a.tokens"];
        let d = 16;
        for b in 0..2 {
            for tok in 0..steps {
                let at = (b * steps + tok) * d;
                let same = before.data[at..at + d] == after.data[at..at + d];
                if tok + 1 < steps {
                    assert!(
                        same,
                        "{}: token {tok} changed when only the last frame did",
                        backend.name()
                    );
                } else {
                    assert!(
                        !same,
                        "{}: the last token must see the last frame",
                        backend.name()
                    );
                }
            }
        }
    }
}

/// Every weight of the hand-built model, chosen by hand.
fn hand_built_weights() -> BTreeMap<String, Tensor> {
    let t =
        |shape: Vec<usize>, d: &[f64]| Tensor::new(shape, d.iter().map(|&v| v as f32).collect());
    let p = "streams.s.";
    let mut w = BTreeMap::new();
    let mut put = |n: &str, shape: Vec<usize>, d: &[f64]| {
        w.insert(format!("{p}{n}"), t(shape, d));
    };
    put("embed.weight", vec![2, 1], &[1.0, -1.0]);
    put("embed.bias", vec![2], &[0.5, 0.0]);
    put("blocks.0.norm1.weight", vec![2], &[1.0, 2.0]);
    put("blocks.0.norm1.bias", vec![2], &[0.0, 0.5]);
    put("blocks.0.attn.q.weight", vec![2, 2], &[1.0, 0.0, 0.0, 1.0]);
    put("blocks.0.attn.q.bias", vec![2], &[0.0, 0.0]);
    put("blocks.0.attn.k.weight", vec![2, 2], &[0.5, 0.5, -0.5, 0.5]);
    put("blocks.0.attn.k.bias", vec![2], &[0.1, 0.0]);
    put("blocks.0.attn.v.weight", vec![2, 2], &[1.0, 1.0, 0.0, 2.0]);
    put("blocks.0.attn.v.bias", vec![2], &[0.0, -0.2]);
    put("blocks.0.attn.o.weight", vec![2, 2], &[0.5, 0.0, 0.25, 1.0]);
    put("blocks.0.attn.o.bias", vec![2], &[0.0, 0.1]);
    put("blocks.0.norm2.weight", vec![2], &[1.0, 1.0]);
    put("blocks.0.norm2.bias", vec![2], &[0.0, 0.0]);
    put(
        "blocks.0.mlp.fc1.weight",
        vec![2, 2],
        &[1.0, -1.0, 0.5, 0.5],
    );
    put("blocks.0.mlp.fc1.bias", vec![2], &[0.0, 0.3]);
    put(
        "blocks.0.mlp.fc2.weight",
        vec![2, 2],
        &[1.0, 0.0, -1.0, 1.0],
    );
    put("blocks.0.mlp.fc2.bias", vec![2], &[0.0, 0.0]);
    put("norm.weight", vec![2], &[1.0, 0.5]);
    put("norm.bias", vec![2], &[0.0, 0.0]);
    w.insert("head.weight".into(), t(vec![1, 2], &[2.0, -1.0]));
    w.insert("head.bias".into(), t(vec![1], &[0.1]));
    w
}

/// `w v + b` for a 2 × 2 row-major `w`, in f64.
fn lin(v: [f64; 2], w: [f64; 4], b: [f64; 2]) -> [f64; 2] {
    [
        w[0] * v[0] + w[1] * v[1] + b[0],
        w[2] * v[0] + w[3] * v[1] + b[1],
    ]
}

/// Layer norm of a 2-vector with the model's epsilon 1e-6, in f64.
fn ln(v: [f64; 2], g: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    let m = (v[0] + v[1]) / 2.0;
    let var = ((v[0] - m).powi(2) + (v[1] - m).powi(2)) / 2.0;
    let s = (var + 1e-6).sqrt();
    [(v[0] - m) / s * g[0] + b[0], (v[1] - m) / s * g[1] + b[1]]
}

/// The error function by its Taylor series, exact enough for |x| < 3.
fn erf(x: f64) -> f64 {
    // Abramowitz-Stegun 7.1.26 is not used here: a 30-term Taylor series is exact enough for |x| < 3.
    let mut sum = 0.0;
    let mut term = x;
    for n in 0..60 {
        sum += term / (2 * n + 1) as f64;
        term *= -x * x / (n + 1) as f64;
    }
    sum * 2.0 / std::f64::consts::PI.sqrt()
}

/// The exact (erf) GELU, in f64.
fn gelu(v: f64) -> f64 {
    0.5 * v * (1.0 + erf(v / 2f64.sqrt()))
}

/// The hand-built block's attention by hand: norm1, one head over both
/// tokens, the output projection, added to `tok` in place.
fn attention_by_hand(tok: &mut [[f64; 2]]) {
    let h: Vec<[f64; 2]> = tok.iter().map(|&t| ln(t, [1.0, 2.0], [0.0, 0.5])).collect();
    let q: Vec<[f64; 2]> = h
        .iter()
        .map(|&v| lin(v, [1.0, 0.0, 0.0, 1.0], [0.0, 0.0]))
        .collect();
    let k: Vec<[f64; 2]> = h
        .iter()
        .map(|&v| lin(v, [0.5, 0.5, -0.5, 0.5], [0.1, 0.0]))
        .collect();
    let v: Vec<[f64; 2]> = h
        .iter()
        .map(|&u| lin(u, [1.0, 1.0, 0.0, 2.0], [0.0, -0.2]))
        .collect();
    for i in 0..2 {
        let s: Vec<f64> = (0..2)
            .map(|j| (q[i][0] * k[j][0] + q[i][1] * k[j][1]) / 2f64.sqrt())
            .collect();
        let mx = s[0].max(s[1]);
        let e: Vec<f64> = s.iter().map(|z| (z - mx).exp()).collect();
        let z = e[0] + e[1];
        let a = [
            (e[0] * v[0][0] + e[1] * v[1][0]) / z,
            (e[0] * v[0][1] + e[1] * v[1][1]) / z,
        ];
        let o = lin(a, [0.5, 0.0, 0.25, 1.0], [0.0, 0.1]);
        tok[i] = [tok[i][0] + o[0], tok[i][1] + o[1]];
    }
}

/// The hand-built model's probability for speed codes 1 and 3, computed in
/// f64 from the formulas of MODEL.md section 4.
fn hand_built_probability() -> f64 {
    let x = [1.0f64, 3.0]; // speed codes of the two frames
    let mut tok: Vec<[f64; 2]> = x.iter().map(|&v| [v * 1.0 + 0.5, -v]).collect();
    attention_by_hand(&mut tok);
    // Rows are independent from here on; attention read the pre-residual h of both tokens above.
    for t in tok.iter_mut() {
        let h2 = ln(*t, [1.0, 1.0], [0.0, 0.0]);
        let f = lin(h2, [1.0, -1.0, 0.5, 0.5], [0.0, 0.3]);
        let f = lin([gelu(f[0]), gelu(f[1])], [1.0, 0.0, -1.0, 1.0], [0.0, 0.0]);
        *t = [t[0] + f[0], t[1] + f[1]];
        *t = ln(*t, [1.0, 0.5], [0.0, 0.0]);
    }
    let pooled = [(tok[0][0] + tok[1][0]) / 2.0, (tok[0][1] + tok[1][1]) / 2.0];
    let logit = 2.0 * pooled[0] - pooled[1] + 0.1;
    1.0 / (1.0 + (-logit).exp())
}

/// d_model 2, one head, one block, one feature over 2 frames, every weight
/// chosen by hand; the expected output is computed here in f64 from the
/// formulas of MODEL.md section 4, independently of the engine's kernels.
#[test]
fn hand_built_model() {
    let json = r#"{ "format": "vitped-1", "frames": 2, "norm_eps": 1e-6, "streams": [
        { "kind": "nonvisual", "name": "s", "features": ["speed"], "normalize": false, "pos_encoding": "none",
          "d_model": 2, "heads": 1, "layers": 1, "mlp_dim": 2 } ], "fusion": { "kind": "gap" } }"#;
    let m = Model::from_tensors(json, hand_built_weights()).unwrap();

    // The same forward pass by hand, in f64.
    let want = hand_built_probability();

    let inputs = BTreeMap::from([("s".to_string(), Tensor::new(vec![1, 2, 1], vec![1.0, 3.0]))]);
    for backend in [Backend::cpu(), Backend::gpu(gpu())] {
        let got = predict(&m, &backend, 1, &inputs, &[]).probability[0] as f64;
        assert!(
            (got - want).abs() < 1e-5,
            "{}: got {got}, by hand {want}",
            backend.name()
        );
    }
}

#[test]
fn presets_load_and_agree() {
    let g = Backend::gpu(gpu());
    for (name, json) in vitped::model::presets::PRESETS {
        let m = Model::init(json, 0).unwrap_or_else(|e| panic!("{name}: {e}"));
        if *name == "spatiotemporal-224" {
            // 14 GFLOP per clip: checked at batch 1 to keep the suite short.
            let inputs = synthetic_inputs(&m, 1, 2);
            let c = predict(&m, &Backend::cpu(), 1, &inputs, &[]);
            let p = predict(&m, &g, 1, &inputs, &[]);
            assert_close(&p.probability, &c.probability, 1e-4, name);
            continue;
        }
        let inputs = synthetic_inputs(&m, 2, 2);
        let c = predict(&m, &Backend::cpu(), 2, &inputs, &[]);
        let p = predict(&m, &g, 2, &inputs, &[]);
        assert_close(&p.probability, &c.probability, 1e-4, name);
    }
}

#[test]
fn f16_and_bf16_tensors_are_widened() {
    use safetensors::tensor::{Dtype, TensorView};
    let json = include_str!("../weights/configs/bbox-only.json");
    let m = Model::init(json, 4).unwrap();
    let scratch = common::tmp("f16");
    let dir = scratch.to_path_buf();
    std::fs::create_dir_all(&dir).unwrap();
    let f32_path = dir.join("m.safetensors");
    m.save(&f32_path).unwrap();
    let file = vitped::io::read(&f32_path).unwrap();
    for (dtype, name) in [(Dtype::F16, "f16"), (Dtype::BF16, "bf16")] {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = file
            .tensors
            .iter()
            .map(|(n, t)| {
                let b: Vec<u8> = t
                    .data
                    .iter()
                    .flat_map(|&v| match dtype {
                        Dtype::F16 => half::f16::from_f32(v).to_le_bytes(),
                        _ => half::bf16::from_f32(v).to_le_bytes(),
                    })
                    .collect();
                (n.clone(), b, t.shape.clone())
            })
            .collect();
        let views: Vec<(String, TensorView)> = bytes
            .iter()
            .map(|(n, b, s)| (n.clone(), TensorView::new(dtype, s.clone(), b).unwrap()))
            .collect();
        let meta = Some(std::collections::HashMap::from([(
            "vitped.config".to_string(),
            json.to_string(),
        )]));
        let path = dir.join(format!("m-{name}.safetensors"));
        std::fs::write(&path, safetensors::serialize(views, &meta).unwrap()).unwrap();
        let half_model = Model::load(&path).unwrap();
        assert_eq!(half_model.dtypes["head.weight"], format!("{dtype:?}"));
        let inputs = synthetic_inputs(&m, 2, 9);
        let a = predict(&m, &Backend::cpu(), 2, &inputs, &[]).probability;
        let b = predict(&half_model, &Backend::cpu(), 2, &inputs, &[]).probability;
        // Only the rounding of the weights differs.
        assert_close(&b, &a, 2e-2, name);
        assert_ne!(a, b, "{name}: weights should have been rounded");
    }
}

#[test]
fn tensors_over_the_storage_binding_are_refused_by_name() {
    let m = Model::init(
        include_str!("../weights/configs/spatiotemporal-224.json"),
        0,
    )
    .unwrap();
    let graph = m.graph(32).unwrap();
    let err = Backend::gpu(gpu())
        .plan(&graph, &[graph.outputs["probability"]])
        .err()
        .expect("must refuse");
    let e = err.to_string();
    assert!(
        e.contains("local_context") && e.contains("MiB") && e.contains("storage binding"),
        "{e}"
    );
}

/// `Plan::run_with` (inputs read in place, what `Session` does on the CPU)
/// gives what writing the inputs and running gives, and refuses a wrong length.
#[test]
fn inputs_read_in_place_equal_inputs_copied() {
    let (_, json) = &cases()[0];
    let m = Model::init(json, 2).unwrap();
    let g = m.graph(3).unwrap();
    let prob = g.outputs["probability"];
    let inputs = synthetic_inputs(&m, 3, 4);
    let given: Vec<(usize, &[f32])> = g
        .inputs
        .iter()
        .map(|(name, id)| (*id, &inputs[name].data[..]))
        .collect();
    let mut a = Backend::cpu().plan(&g, &[prob]).unwrap();
    for (id, d) in &given {
        a.write_input(*id, d).unwrap();
    }
    a.run().unwrap();
    let mut b = Backend::cpu().plan(&g, &[prob]).unwrap();
    b.run_with(&given).unwrap();
    assert_eq!(a.read(prob).unwrap(), b.read(prob).unwrap());
    let short: Vec<(usize, &[f32])> = given.iter().map(|(id, d)| (*id, &d[1..])).collect();
    let e = b.run_with(&short).unwrap_err().to_string();
    assert!(e.contains("were given"), "{e}");
}

/// `rewritten` (a graph of model `m` at batch 3 with some ops fused or
/// folded) against `plain` from the CPU: CPU within 1e-5, `gpu` within 1e-4.
fn assert_rewrite_agrees(
    m: &Model,
    plain: &vitped::graph::Graph,
    rewritten: &vitped::graph::Graph,
    gpu: &Backend,
    what: &str,
) {
    let inputs = synthetic_inputs(m, 3, 7);
    // Planned as written: the backends' own passes would rewrite `plain`.
    let run = |graph: &vitped::graph::Graph, b: &Backend| {
        Session::from_graph(graph, &common::as_written(b.clone(), None), 3, &[])
            .expect("plan")
            .predict(&inputs)
            .expect("predict")
            .probability
    };
    let want = run(plain, &Backend::cpu());
    assert_close(
        &run(rewritten, &Backend::cpu()),
        &want,
        1e-5,
        &format!("{what} cpu"),
    );
    assert_close(&run(rewritten, gpu), &want, 1e-4, &format!("{what} gpu"));
}

/// Small encoder blocks fused into one `EncoderBlock` op compute what the
/// block's seven ops compute: on the CPU to 1e-5, on the GPU (the fused
/// kernel) to the GPU tolerance, for every option that fuses.
#[test]
fn fused_blocks_equal_the_unfused_ops() {
    let g = Backend::gpu(gpu());
    let mut fused_cases = 0;
    for (i, (what, json)) in cases().into_iter().enumerate() {
        let m = Model::init(&json, i as u64).unwrap_or_else(|e| panic!("{what}: {e}"));
        let plain = m.graph(3).unwrap();
        let Some(fused) = vitped::passes::fuse_blocks(&plain) else {
            continue;
        };
        let blocks = fused
            .ops
            .iter()
            .filter(|o| vitped::ops::OpInfo::name(*o) == "encoder_block")
            .count();
        if blocks == 0 {
            continue;
        }
        fused_cases += 1;
        // Unfused, a block is 7 ops.
        assert_eq!(plain.ops.len(), fused.ops.len() + 6 * blocks, "{what}");
        assert_rewrite_agrees(&m, &plain, &fused, &g, &format!("{what}: fused"));
    }
    assert!(
        fused_cases >= 4,
        "only {fused_cases} cases have blocks that fuse"
    );
}

/// Inputs written in place through mappings (lavapipe: unified memory) and
/// through the queue's staging copy give the same outputs, run after run
/// with new inputs each time.
#[test]
fn mapped_and_staged_inputs_agree() {
    use vitped::gpu::GpuPlan;
    use vitped::runtime::backend::Plan;
    let ctx = gpu();
    let m = Model::init(include_str!("../weights/configs/small-multimodal.json"), 3).unwrap();
    let graph = m.graph(2).unwrap();
    let prob = graph.outputs["probability"];
    let options = Backend::gpu(ctx.clone()).resolved();
    let mut mapped = GpuPlan::new(&ctx, &graph, &[prob], &options).unwrap();
    assert!(
        mapped.mapped_inputs(),
        "lavapipe should write inputs in place"
    );
    let mut staged = GpuPlan::new(&ctx, &graph, &[prob], &options).unwrap();
    staged.use_staging_writes();
    for seed in [1, 2, 3] {
        let inputs = synthetic_inputs(&m, 2, seed);
        let mut outs = Vec::new();
        for plan in [&mut mapped, &mut staged] {
            for (name, id) in &graph.inputs {
                plan.write_input(*id, &inputs[name].data).unwrap();
            }
            plan.run().unwrap();
            outs.push(plan.read(prob).unwrap().to_vec());
        }
        assert_eq!(outs[0], outs[1], "seed {seed}");
        if seed > 1 {
            assert_ne!(outs[0], [0.0, 0.0]);
        }
    }
}

/// Each LayerNorm before a block's qkv and fc1 layers folded into that layer
/// (`ops::RowNorm`, the default) against the LayerNorm ops of their own, on
/// both backends; the folded graph has two ops fewer per block.
#[test]
fn folded_norms_equal_the_unfolded_ops() {
    let g = Backend::gpu(gpu());
    let mut folded_cases = 0;
    for (i, (what, json)) in cases().into_iter().enumerate() {
        let m = Model::init(&json, i as u64).unwrap_or_else(|e| panic!("{what}: {e}"));
        let plain = m.graph(3).unwrap();
        let folded = vitped::passes::fold_norms(&plain).unwrap_or_else(|| plain.clone());
        let norms = |graph: &vitped::graph::Graph| {
            graph
                .ops
                .iter()
                .filter(|o| matches!(o, vitped::ops::Op::Linear(l) if l.norm.is_some()))
                .count()
        };
        let count = norms(&folded);
        assert_eq!(norms(&plain), 0, "{what}");
        assert_eq!(plain.ops.len(), folded.ops.len() + count, "{what}");
        if count == 0 {
            continue;
        }
        folded_cases += 1;
        assert_rewrite_agrees(&m, &plain, &folded, &g, &format!("{what}: folded"));
    }
    assert!(folded_cases >= 4, "only {folded_cases} cases fold norms");
}

/// Linear weights stored as f16 (`PlanOptions::f16_weights`) and linear
/// layers multiplying in f16 (`PlanOptions::f16_arithmetic`, in each kernel
/// family: lavapipe has `SHADER_F16`): every preset's probabilities within
/// 1e-3 of the CPU's f32, and the plan really stores or multiplies in f16.
#[test]
fn f16_weights_and_arithmetic_stay_within_1e_3_of_f32() {
    use vitped::runtime::options::KernelFamily;
    let ctx = gpu();
    assert!(ctx.facts().f16, "this adapter lacks SHADER_F16");
    let base = Backend::gpu(ctx.clone()).resolved();
    let weights = vitped::runtime::options::Resolved {
        f16_weights: true,
        ..base
    };
    let arith = |kernels| vitped::runtime::options::Resolved {
        f16_arithmetic: true,
        kernels,
        ..base
    };
    let cases = [
        ("f16 weights", weights),
        ("f16 arithmetic, subgroup", arith(KernelFamily::Subgroup)),
        ("f16 arithmetic, blocked", arith(KernelFamily::Blocked)),
        ("f16 arithmetic, tiled", arith(KernelFamily::Tiled)),
        (
            "both",
            vitped::runtime::options::Resolved {
                f16_weights: true,
                ..arith(KernelFamily::Subgroup)
            },
        ),
    ];
    for (name, json) in vitped::model::presets::PRESETS {
        let n = if *name == "spatiotemporal-224" { 1 } else { 2 };
        let m = Model::init(json, 0).unwrap_or_else(|e| panic!("{name}: {e}"));
        let graph = m.graph(n).unwrap();
        let inputs = synthetic_inputs(&m, n, 2);
        let want = run_plan(
            Backend::cpu()
                .plan(&graph, &[graph.outputs["probability"]])
                .unwrap(),
            &graph,
            &inputs,
        );
        // The large preset in lavapipe's own family only (each case costs
        // seconds there); the others in every family.
        let cases = if *name == "spatiotemporal-224" {
            &cases[..2]
        } else {
            &cases[..]
        };
        for (what, options) in cases {
            let got = f16_plan_run(&ctx, &graph, &inputs, options, &format!("{name}, {what}"));
            let worst = got
                .iter()
                .zip(&want)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
            assert!(
                worst <= 1e-3,
                "{name}, {what}: differs from f32 by {worst:e}"
            );
            eprintln!("{name}, {what}: largest probability difference {worst:e}");
        }
    }
}

/// Writes `inputs`, runs `plan` once and reads the probabilities.
fn run_plan(
    mut plan: Box<dyn vitped::runtime::backend::Plan>,
    graph: &vitped::graph::Graph,
    inputs: &BTreeMap<String, Tensor>,
) -> Vec<f32> {
    for (input, id) in &graph.inputs {
        plan.write_input(*id, &inputs[input].data).unwrap();
    }
    plan.run().unwrap();
    plan.read(graph.outputs["probability"]).unwrap().to_vec()
}

/// The probabilities of a GPU plan made with `options`, which must store
/// some weight as f16 or run some kernel in f16, as they ask.
fn f16_plan_run(
    ctx: &std::sync::Arc<vitped::gpu::GpuContext>,
    graph: &vitped::graph::Graph,
    inputs: &BTreeMap<String, Tensor>,
    options: &vitped::runtime::options::Resolved,
    what: &str,
) -> Vec<f32> {
    let prob = graph.outputs["probability"];
    let plan = vitped::gpu::GpuPlan::new(ctx, graph, &[prob], options)
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    assert_eq!(
        plan.f16_values() > 0,
        options.f16_weights,
        "{what}: f16 storage"
    );
    use vitped::runtime::backend::Plan;
    let f16_kernels = plan
        .kernels()
        .iter()
        .flatten()
        .filter(|k| k.ends_with("_f16"))
        .count();
    assert_eq!(
        f16_kernels > 0,
        options.f16_arithmetic,
        "{what}: f16 kernels"
    );
    run_plan(Box::new(plan), graph, inputs)
}
