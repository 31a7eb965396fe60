//! Scoring a classifier's predictions (DESIGN.md 2.9) — in the SDK so that the host's
//! experiments and a classifier plugin's own tests score the same way: argmax accuracy, the boundary-constraint
//! accuracy for a bound b (an object counts iff its true class's output is ≥ 1 − b and every
//! other output ≤ b), the MSE over all outputs against one-hot targets, and the confusion
//! matrix. An object whose true class is not among the classifier's classes counts as wrong,
//! with a target of all zeros.

use serde::Serialize;

/// One object's prediction: its true label and the classifier's output per class.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    /// The true label.
    pub label: String,
    /// The predicted label.
    pub predicted: String,
    /// One output per class, in the order of the classes.
    pub outputs: Vec<f64>,
}

/// The scores of a set of predictions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Objects scored.
    pub objects: usize,
    /// Share whose predicted label is the true one.
    pub accuracy: f64,
    /// Boundary-constraint accuracy at b = 0.1.
    pub boundary_01: f64,
    /// Boundary-constraint accuracy at b = 0.2.
    pub boundary_02: f64,
    /// Mean squared error over objects × classes.
    pub mse: f64,
    /// `confusion[true][predicted]`, in class order.
    pub confusion: Vec<Vec<usize>>,
    /// The classes, in order.
    pub classes: Vec<String>,
}

impl Evaluation {
    /// Each class's accuracy (its recall: the share of its objects predicted as it), in class
    /// order; `None` for a class with no object scored.
    pub fn class_accuracy(&self) -> Vec<Option<f64>> {
        self.confusion
            .iter()
            .enumerate()
            .map(|(k, row)| {
                let total: usize = row.iter().sum();
                (total > 0).then(|| row[k] as f64 / total as f64)
            })
            .collect()
    }
}

/// Whether an object passes the boundary constraint at `b`.
pub fn within_boundary(outputs: &[f64], truth: Option<usize>, b: f64) -> bool {
    let Some(truth) = truth else { return false };
    outputs.iter().enumerate().all(|(k, &y)| if k == truth { y >= 1.0 - b } else { y <= b })
}

/// Scores predictions against `classes` (the classifier's output order).
pub fn evaluate(predictions: &[Scored], classes: &[String]) -> Evaluation {
    let index = |label: &str| classes.iter().position(|c| c == label);
    let n = predictions.len();
    let mut confusion = vec![vec![0usize; classes.len()]; classes.len()];
    let (mut correct, mut b1, mut b2, mut sq) = (0usize, 0usize, 0usize, 0.0);
    for p in predictions {
        let truth = index(&p.label);
        if p.label == p.predicted {
            correct += 1;
        }
        if let (Some(t), Some(q)) = (truth, index(&p.predicted)) {
            confusion[t][q] += 1;
        }
        b1 += usize::from(within_boundary(&p.outputs, truth, 0.1));
        b2 += usize::from(within_boundary(&p.outputs, truth, 0.2));
        for (k, &y) in p.outputs.iter().enumerate() {
            let target = if Some(k) == truth { 1.0 } else { 0.0 };
            sq += (y - target) * (y - target);
        }
    }
    let share = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };
    let cells = n * classes.len().max(1);
    Evaluation {
        objects: n,
        accuracy: share(correct),
        boundary_01: share(b1),
        boundary_02: share(b2),
        mse: if cells == 0 { 0.0 } else { sq / cells as f64 },
        confusion,
        classes: classes.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scored(label: &str, predicted: &str, outputs: &[f64]) -> Scored {
        Scored { label: label.into(), predicted: predicted.into(), outputs: outputs.to_vec() }
    }

    #[test]
    fn boundary_constraint_semantics() {
        assert!(within_boundary(&[0.85, 0.1], Some(0), 0.2));
        assert!(!within_boundary(&[0.85, 0.1], Some(0), 0.1), "0.85 < 0.9");
        assert!(!within_boundary(&[0.95, 0.3], Some(0), 0.2), "the other output 0.3 > 0.2");
        assert!(!within_boundary(&[0.95, 0.0], None, 0.2), "an unknown class is wrong");
    }

    #[test]
    fn scores_hand_made_predictions() {
        let classes = vec!["a".to_string(), "b".to_string()];
        let e = evaluate(
            &[
                scored("a", "a", &[0.95, 0.05]),
                scored("b", "a", &[0.6, 0.4]),
                scored("b", "b", &[0.15, 0.85]),
            ],
            &classes,
        );
        assert!((e.accuracy - 2.0 / 3.0).abs() < 1e-12);
        assert!((e.boundary_01 - 1.0 / 3.0).abs() < 1e-12);
        assert!((e.boundary_02 - 2.0 / 3.0).abs() < 1e-12);
        let sq = 0.05f64.powi(2) * 2.0 + 0.6f64.powi(2) * 2.0 + 0.15f64.powi(2) * 2.0;
        assert!((e.mse - sq / 6.0).abs() < 1e-12);
        assert_eq!(e.confusion, vec![vec![1, 0], vec![1, 1]]);
        assert_eq!(e.class_accuracy(), vec![Some(1.0), Some(0.5)]);
    }
}
