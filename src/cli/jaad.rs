//! `vitped dataset` and `vitped eval`: the JAAD benchmark from the command line.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

use super::SplitArgs;
use crate::config::{Feature, SpeedEncoding, Stream};
use crate::data::sequences::{features, windows, Subset, Window};
use crate::error::{Error, Result};
use crate::metrics::evaluate;
use crate::model::Model;
use crate::session::{Backend, Session};
use crate::tensor::Tensor;

/// (stream name, features, normalize, speed encoding) of every non-visual input.
type FeatureSpec = (String, Vec<Feature>, bool, SpeedEncoding);

fn model_features(model: &Model) -> Result<Vec<FeatureSpec>> {
    let mut out: Vec<FeatureSpec> = Vec::new();
    for m in model.config.members() {
        for s in &m.streams {
            match s {
                Stream::NonVisual(n) if !out.iter().any(|o| o.0 == n.name) => {
                    out.push((n.name.clone(), n.features.clone(), n.normalize, n.speed_encoding))
                }
                Stream::NonVisual(_) => {}
                Stream::Vivit(v) => {
                    return Err(Error::Other(format!(
                        "stream `{}` is visual: JAAD's videos are not available here, so only non-visual models can be evaluated",
                        v.name
                    )))
                }
            }
        }
    }
    Ok(out)
}

fn stack(ws: &[Window], spec: &FeatureSpec) -> Tensor {
    let rows: Vec<Vec<f32>> = ws
        .iter()
        .map(|w| features(w, &spec.1, spec.2, spec.3))
        .collect();
    let steps = if spec.2 { 15 } else { 16 };
    let width = rows.first().map_or(0, |r| r.len() / steps);
    Tensor::new(vec![ws.len(), steps, width], rows.concat())
}

pub fn dataset(data: &SplitArgs, weights: Option<&Path>, out: &Path) -> Result<()> {
    let ws = windows(&data.jaad, Subset::parse(&data.subset)?, &data.split)?;
    let specs = match weights {
        Some(p) => model_features(&Model::load(p)?)?,
        None => vec![
            (
                "bbox".into(),
                vec![Feature::Bbox],
                true,
                SpeedEncoding::Code,
            ),
            (
                "nonvisual".into(),
                vec![Feature::Bbox, Feature::Center, Feature::Speed],
                true,
                SpeedEncoding::Onehot,
            ),
        ],
    };
    let mut t = BTreeMap::new();
    for spec in &specs {
        t.insert(spec.0.clone(), stack(&ws, spec));
    }
    let n = ws.len();
    t.insert(
        "label".into(),
        Tensor::new(vec![n], ws.iter().map(|w| f32::from(w.label)).collect()),
    );
    t.insert(
        "start_frame".into(),
        Tensor::new(vec![n], ws.iter().map(|w| w.start_frame as f32).collect()),
    );
    // Ids as text in the metadata: safetensors holds numbers only.
    let ids: Vec<String> = ws
        .iter()
        .map(|w| format!("{}/{}", w.video, w.pedestrian))
        .collect();
    let meta = HashMap::from([
        (
            "vitped.samples".to_string(),
            serde_json::to_string(&ids).unwrap(),
        ),
        (
            "vitped.note".to_string(),
            "pose features are zeros: JAAD pose data is not available".to_string(),
        ),
    ]);
    crate::io::write(out, &t, meta)?;
    eprintln!(
        "wrote {} windows ({} positive) to {}",
        n,
        ws.iter().filter(|w| w.label == 1).count(),
        out.display()
    );
    Ok(())
}

pub fn eval(
    data: &SplitArgs,
    weights: &Path,
    predictions: Option<&Path>,
    json: bool,
    batch: usize,
    backend: &Backend,
) -> Result<()> {
    let subset = Subset::parse(&data.subset)?;
    let model = Model::load(weights)?;
    let specs = model_features(&model)?;
    if specs.iter().any(|s| s.1.contains(&Feature::Pose)) {
        eprintln!("notice: pose features are zeros (JAAD pose data is not available)");
    }
    let ws = windows(&data.jaad, subset, &data.split)?;
    let inputs: BTreeMap<String, Tensor> =
        specs.iter().map(|s| (s.0.clone(), stack(&ws, s))).collect();
    let mut session = Session::new(&model, backend, batch.max(1), &[])?;
    let probs = session.predict(&inputs)?.probability;
    let labels: Vec<u8> = ws.iter().map(|w| w.label).collect();
    let m = evaluate(&labels, &probs);
    if let Some(p) = predictions {
        let mut f = std::io::BufWriter::new(std::fs::File::create(p).map_err(|e| Error::io(p, e))?);
        let io = |e| Error::io(p, e);
        writeln!(f, "video,pedestrian,start_frame,label,probability").map_err(io)?;
        for (w, pr) in ws.iter().zip(&probs) {
            writeln!(
                f,
                "{},{},{},{},{pr}",
                w.video, w.pedestrian, w.start_frame, w.label
            )
            .map_err(io)?;
        }
    }
    if json {
        println!(
            "{}",
            serde_json::json!({
                "samples": m.samples, "positives": m.positives, "accuracy": m.accuracy, "auc": m.auc,
                "balanced_accuracy": m.balanced_accuracy, "f1": m.f1, "precision": m.precision, "recall": m.recall
            })
        );
    } else {
        println!(
            "{} on jaad_{} {} ({})",
            weights.display(),
            if subset == Subset::All { "all" } else { "beh" },
            data.split,
            backend.name()
        );
        println!("samples {}  positives {}", m.samples, m.positives);
        println!(
            "accuracy {:.3}  auc {:.3}  balanced_accuracy {:.3}  f1 {:.3}  precision {:.3}  recall {:.3}",
            m.accuracy, m.auc, m.balanced_accuracy, m.f1, m.precision, m.recall
        );
    }
    Ok(())
}
