//! The engine against Keras: every case of tests/fixtures/golden (written by
//! tools/make_golden.py from the Keras reference, tools/vitped_keras) runs on
//! the CPU and the GPU backends. Probabilities must match Keras within 1e-4,
//! intermediates within 1e-3 relative (max(1, |value|)).

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::{gpu, max_rel_err};
use vitped::io::tensor::Tensor;
use vitped::{Backend, Model, Session};

struct Case {
    name: String,
    model: Model,
    inputs: BTreeMap<String, Tensor>,
    outputs: BTreeMap<String, Tensor>,
    versions: String,
}

fn load(path: &Path) -> Case {
    let file = vitped::io::read(path).unwrap_or_else(|e| panic!("{e}"));
    let (mut inputs, mut outputs, mut weights) =
        (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    for (k, t) in file.tensors {
        if let Some(s) = k.strip_prefix("golden.input.") {
            inputs.insert(s.to_string(), t);
        } else if let Some(s) = k.strip_prefix("golden.output.") {
            outputs.insert(s.to_string(), t);
        } else {
            weights.insert(k, t);
        }
    }
    let meta = |k: &str| file.metadata.get(k).cloned().unwrap_or_default();
    let model = Model::from_tensors(&meta("vitped.config"), weights)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Case {
        name: meta("golden.case"),
        model,
        inputs,
        outputs,
        versions: format!(
            "Keras {} on {} {}",
            meta("golden.keras"),
            meta("golden.backend"),
            meta("golden.jax")
        ),
    }
}

fn cases() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/golden");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    v.sort();
    v
}

fn check(backend: &Backend) {
    let paths = cases();
    assert!(
        paths.len() >= 14,
        "expected every golden case, found {}",
        paths.len()
    );
    let mut failures = Vec::new();
    for path in paths {
        let c = load(&path);
        let taps: Vec<&str> = c
            .outputs
            .keys()
            .filter(|k| *k != "probability")
            .map(String::as_str)
            .collect();
        assert!(
            c.outputs.contains_key("probability"),
            "{}: no probability",
            c.name
        );
        let batch = c.inputs.values().next().unwrap().shape[0];
        let mut s = Session::new(&c.model, backend, batch, &taps)
            .unwrap_or_else(|e| panic!("{}: {e}", c.name));
        let got = s
            .predict(&c.inputs)
            .unwrap_or_else(|e| panic!("{}: {e}", c.name));
        let want = &c.outputs["probability"].data;
        let perr = vitped::runtime::backend::max_abs_diff(&got.probability, want);
        assert_eq!(
            got.probability.len(),
            want.len(),
            "{}: sample count",
            c.name
        );
        if perr > 1e-4 {
            failures.push(format!(
                "{}: probability off by {perr:e} ({})",
                c.name, c.versions
            ));
        }
        let mut worst_tap = 0.0f32;
        for t in &taps {
            let e = max_rel_err(&got.taps[*t].data, &c.outputs[*t].data);
            worst_tap = worst_tap.max(e);
            if e > 1e-3 {
                failures.push(format!("{}: {t} off by {e:e} relative", c.name));
            }
        }
        eprintln!(
            "{}: probability within {perr:.1e}, {} intermediates within {worst_tap:.1e}",
            c.name,
            taps.len()
        );
    }
    assert!(
        failures.is_empty(),
        "{} disagrees with Keras:\n{}",
        backend.name(),
        failures.join("\n")
    );
}

#[test]
fn cpu_matches_keras() {
    check(&Backend::cpu());
}

#[test]
fn gpu_matches_keras() {
    check(&Backend::gpu(gpu()));
}
