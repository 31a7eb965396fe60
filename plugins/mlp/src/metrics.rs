//! The MLP's reading of its outputs: the predicted class is the largest output (the first on
//! ties), and its scores are evaluated by the SDK's one implementation of DESIGN.md 2.9
//! ([`dfr_plugin_sdk::evaluation`]), which the host's experiments use too.
//!
//! The functions here take the true labels, the class order and a score matrix (objects ×
//! classes, column j the output for `classes[j]`) and refuse mismatched shapes and an empty set
//! of objects with [`MlpError::Shape`].

use dfr_plugin_sdk::evaluation::{Evaluation, Scored, evaluate};
use ndarray::{ArrayView1, ArrayView2};

use crate::errors::MlpError;

/// The index of the largest output, the first on ties (NaN outputs never win).
pub fn argmax(outputs: ArrayView1<'_, f64>) -> usize {
    let mut best = 0;
    let mut best_value = f64::NEG_INFINITY;
    for (j, &v) in outputs.iter().enumerate() {
        if v > best_value {
            best = j;
            best_value = v;
        }
    }
    best
}

/// Checks the shapes, then scores each object as predicting its largest output's class.
pub fn evaluation<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<Evaluation, MlpError> {
    if labels.len() != scores.nrows() {
        return Err(MlpError::Shape(format!(
            "{} labels but {} rows of scores",
            labels.len(),
            scores.nrows()
        )));
    }
    if classes.len() != scores.ncols() {
        return Err(MlpError::Shape(format!(
            "{} classes but {} columns of scores",
            classes.len(),
            scores.ncols()
        )));
    }
    if labels.is_empty() {
        return Err(MlpError::Shape("no objects to evaluate".into()));
    }
    let names: Vec<String> = classes.iter().map(|c| c.as_ref().to_string()).collect();
    let scored: Vec<Scored> = labels
        .iter()
        .zip(scores.rows())
        .map(|(label, row)| Scored {
            label: label.as_ref().to_string(),
            predicted: names[argmax(row)].clone(),
            outputs: row.to_vec(),
        })
        .collect();
    Ok(evaluate(&scored, &names))
}

/// The share of objects whose largest output is their true class's.
pub fn accuracy<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<f64, MlpError> {
    Ok(evaluation(labels, classes, scores)?.accuracy)
}

/// The mean squared error over all outputs and objects against one-hot targets (the paper's
/// reported MSE; training minimises ½ Σ (y − t)² per object).
pub fn mse<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<f64, MlpError> {
    Ok(evaluation(labels, classes, scores)?.mse)
}

#[cfg(test)]
mod tests {
    use ndarray::{Array2, array};

    use super::*;

    const CLASSES: [&str; 2] = ["a", "b"];

    #[test]
    fn accuracy_takes_the_first_maximum() {
        let scores = array![[0.5, 0.5], [0.2, 0.7], [0.6, 0.4], [0.9, 0.1]];
        let labels = ["a", "a", "a", "c"];
        assert_eq!(argmax(array![0.5, 0.5].view()), 0);
        assert_eq!(argmax(array![f64::NAN, 0.1].view()), 1);
        assert_eq!(accuracy(&labels, &CLASSES, scores.view()).expect("evaluates"), 0.5);
    }

    #[test]
    fn mse_averages_over_objects_and_outputs() {
        let scores = array![[0.9, 0.2], [0.4, 0.6]];
        let labels = ["a", "b"];
        // (0.1² + 0.2² + 0.4² + 0.4²) / 4
        let expected = (0.01 + 0.04 + 0.16 + 0.16) / 4.0;
        let got = mse(&labels, &CLASSES, scores.view()).expect("evaluates");
        assert!((got - expected).abs() < 1e-12, "{got}");
        // An unknown label's targets are all 0.
        let got = mse(&["x"], &CLASSES, array![[0.5, 0.5]].view()).expect("evaluates");
        assert!((got - 0.25).abs() < 1e-12, "{got}");
    }

    #[test]
    fn boundary_and_confusion_come_from_the_sdk() {
        let scores = array![[0.85, 0.1], [0.95, 0.3], [0.1, 0.9], [0.9, 0.05]];
        let e = evaluation(&["a", "a", "b", "zzz"], &CLASSES, scores.view()).expect("evaluates");
        assert_eq!(e.boundary_02, 0.5, "2 of 4: the unknown label counts as wrong");
        assert_eq!(e.confusion, vec![vec![2, 0], vec![0, 1]]);
    }

    #[test]
    fn shapes_are_checked() {
        let scores = array![[0.9, 0.1]];
        assert!(accuracy(&["a", "b"], &CLASSES, scores.view()).is_err());
        assert!(accuracy(&["a"], &["a", "b", "c"], scores.view()).is_err());
        let empty: [&str; 0] = [];
        assert!(mse(&empty, &CLASSES, Array2::zeros((0, 2)).view()).is_err());
    }
}
