//! Measuring: the binary classification metrics of JAAD.md (accuracy, F1,
//! precision and recall at 0.5; ROC AUC on the probabilities; balanced
//! accuracy, what the benchmark's code reports as "AUC"), the [`timing`]
//! harness every benchmark uses, and PNG charts ([`plots`], feature `plots`).
#![warn(missing_docs)]

#[cfg(feature = "plots")]
pub mod plots;
pub mod timing;

/// The metrics of one evaluation. Thresholded ones use p ≥ 0.5 as positive.
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    /// Windows scored.
    pub samples: usize,
    /// Windows labelled crossing.
    pub positives: usize,
    /// Share of windows on the right side of 0.5.
    pub accuracy: f64,
    /// Area under the ROC curve of the probabilities (not reported by the paper).
    pub roc_auc: f64,
    /// (TPR + TNR) / 2 at 0.5: what the paper's tables and the benchmark's
    /// code call "AUC" (`roc_auc_score` on rounded predictions).
    pub balanced_accuracy: f64,
    /// F1 of the crossing class.
    pub f1: f64,
    /// Precision of the crossing class.
    pub precision: f64,
    /// Recall (true-positive rate) of the crossing class.
    pub recall: f64,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

/// ROC AUC: the probability that a random positive scores above a random
/// negative, ties counting half (the Mann–Whitney statistic, as sklearn).
pub fn roc_auc(labels: &[u8], probs: &[f32]) -> f64 {
    let mut idx: Vec<usize> = (0..probs.len()).collect();
    idx.sort_by(|&a, &b| probs[a].total_cmp(&probs[b]));
    // Average ranks over ties.
    let mut rank = vec![0.0f64; probs.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && probs[idx[j + 1]] == probs[idx[i]] {
            j += 1;
        }
        let r = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            rank[idx[k]] = r;
        }
        i = j + 1;
    }
    let pos = labels.iter().filter(|&&l| l == 1).count() as f64;
    let neg = labels.len() as f64 - pos;
    if pos == 0.0 || neg == 0.0 {
        return f64::NAN;
    }
    let sum: f64 = labels
        .iter()
        .zip(&rank)
        .filter(|(l, _)| **l == 1)
        .map(|(_, r)| r)
        .sum();
    (sum - pos * (pos + 1.0) / 2.0) / (pos * neg)
}

/// Points of the ROC curve (false-positive rate, true-positive rate) and of
/// the precision-recall curve (recall, precision), one per distinct threshold,
/// from the highest threshold down; and the (FPR, TPR) and (recall,
/// precision) of the 0.5 operating point.
#[derive(Clone, Debug, Default)]
pub struct Curves {
    /// (FPR, TPR) from (0, 0) up.
    pub roc: Vec<(f64, f64)>,
    /// (recall, precision).
    pub pr: Vec<(f64, f64)>,
    /// (FPR, TPR) at p = 0.5.
    pub roc_at_half: (f64, f64),
    /// (recall, precision) at p = 0.5.
    pub pr_at_half: (f64, f64),
}

/// The curves of `probs` against `labels` (1 = crossing).
pub fn curves(labels: &[u8], probs: &[f32]) -> Curves {
    let mut idx: Vec<usize> = (0..probs.len()).collect();
    idx.sort_by(|&a, &b| probs[b].total_cmp(&probs[a]));
    let pos = labels.iter().filter(|&&l| l == 1).count();
    let neg = labels.len() - pos;
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut c = Curves {
        roc: vec![(0.0, 0.0)],
        pr: Vec::new(),
        ..Default::default()
    };
    let mut i = 0;
    while i < idx.len() {
        let t = probs[idx[i]];
        while i < idx.len() && probs[idx[i]] == t {
            if labels[idx[i]] == 1 {
                tp += 1;
            } else {
                fp += 1;
            }
            i += 1;
        }
        c.roc.push((ratio(fp, neg), ratio(tp, pos)));
        c.pr.push((ratio(tp, pos), ratio(tp, tp + fp)));
    }
    let above = |l: u8| {
        labels
            .iter()
            .zip(probs)
            .filter(|(&x, &p)| x == l && p >= 0.5)
            .count()
    };
    let (tp5, fp5) = (above(1), above(0));
    c.roc_at_half = (ratio(fp5, neg), ratio(tp5, pos));
    c.pr_at_half = (ratio(tp5, pos), ratio(tp5, tp5 + fp5));
    c
}

/// Every metric of `probs` against `labels` (1 = crossing).
pub fn evaluate(labels: &[u8], probs: &[f32]) -> Metrics {
    let (mut tp, mut tn, mut fp, mut fneg) = (0, 0, 0, 0);
    for (&l, &p) in labels.iter().zip(probs) {
        match (l == 1, p >= 0.5) {
            (true, true) => tp += 1,
            (false, false) => tn += 1,
            (false, true) => fp += 1,
            (true, false) => fneg += 1,
        }
    }
    let precision = ratio(tp, tp + fp);
    let recall = ratio(tp, tp + fneg);
    let f1 = if precision + recall == 0.0 {
        0.0
    } else {
        2.0 * precision * recall / (precision + recall)
    };
    Metrics {
        samples: labels.len(),
        positives: tp + fneg,
        accuracy: ratio(tp + tn, labels.len()),
        roc_auc: roc_auc(labels, probs),
        balanced_accuracy: (recall + ratio(tn, tn + fp)) / 2.0,
        f1,
        precision,
        recall,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_hand() {
        // labels 1 1 0 0 1, predictions 0.9 0.4 0.6 0.1 0.8:
        // tp 2, fn 1, fp 1, tn 1.
        let m = evaluate(&[1, 1, 0, 0, 1], &[0.9, 0.4, 0.6, 0.1, 0.8]);
        assert_eq!(m.samples, 5);
        assert_eq!(m.positives, 3);
        assert!((m.accuracy - 3.0 / 5.0).abs() < 1e-12);
        assert!((m.precision - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.f1 - 2.0 / 3.0).abs() < 1e-12);
        // recall 2/3, specificity 1/2.
        assert!((m.balanced_accuracy - (2.0 / 3.0 + 0.5) / 2.0).abs() < 1e-12);
        // Pairs (pos, neg) ranked right: (0.9: 2) (0.4: 1 of 2, above 0.1) (0.8: 2) = 5 of 6.
        assert!((m.roc_auc - 5.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn auc_ties_count_half() {
        assert!((roc_auc(&[1, 0], &[0.5, 0.5]) - 0.5).abs() < 1e-12);
        assert!((roc_auc(&[1, 0, 1, 0], &[0.7, 0.7, 0.9, 0.1]) - 0.875).abs() < 1e-12);
        assert!(roc_auc(&[1, 1], &[0.2, 0.3]).is_nan());
    }

    #[test]
    fn nothing_predicted_positive() {
        let m = evaluate(&[1, 0, 0], &[0.1, 0.2, 0.3]);
        assert_eq!(m.precision, 0.0);
        assert_eq!(m.f1, 0.0);
        assert!((m.balanced_accuracy - 0.5).abs() < 1e-12);
    }
}
