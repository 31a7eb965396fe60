//! Evaluation (DESIGN.md 2.9): pure functions of the true labels, the class order and a score
//! matrix (objects × classes, column j the output for `classes[j]`), as the experiment runner
//! uses them on a predictions table.
//!
//! An object whose true label is not among `classes` (a class the model never saw) counts as
//! wrong for accuracy, boundary accuracy and per-class accuracy; in the MSE its target is all
//! zeros (no output should fire); in the confusion matrix it has no row and is counted in
//! [`ConfusionMatrix::unknown`] under the class it was predicted as.
//!
//! Every function refuses mismatched shapes and an empty set of objects with
//! [`MlpError::Shape`].

use ndarray::{Array2, ArrayView1, ArrayView2};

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

/// Each object's true class index (None: not one of `classes`), after checking the shapes.
fn truth<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<Vec<Option<usize>>, MlpError> {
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
    Ok(labels.iter().map(|l| classes.iter().position(|c| c.as_ref() == l.as_ref())).collect())
}

/// The share of objects whose largest output is their true class's.
pub fn accuracy<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<f64, MlpError> {
    let truth = truth(labels, classes, scores)?;
    let correct =
        truth.iter().zip(scores.rows()).filter(|(t, row)| **t == Some(argmax(row.view()))).count();
    Ok(correct as f64 / truth.len() as f64)
}

/// Whether one object meets the boundary constraint `b`: its true class's output is ≥ 1 − b
/// and every other output is ≤ b.
pub fn meets_boundary(outputs: ArrayView1<'_, f64>, true_class: usize, b: f64) -> bool {
    outputs.iter().enumerate().all(|(j, &y)| if j == true_class { y >= 1.0 - b } else { y <= b })
}

/// Boundary-constraint accuracy for `b` (the paper uses 0.1 and 0.2): the share of objects
/// whose true class's output is ≥ 1 − b while every other output is ≤ b. `b` must be in
/// [0, 1].
pub fn boundary_accuracy<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
    b: f64,
) -> Result<f64, MlpError> {
    if !(0.0..=1.0).contains(&b) {
        return Err(MlpError::Shape(format!("boundary {b} is not in [0, 1]")));
    }
    let truth = truth(labels, classes, scores)?;
    let correct = truth
        .iter()
        .zip(scores.rows())
        .filter(|(t, row)| t.is_some_and(|t| meets_boundary(row.view(), t, b)))
        .count();
    Ok(correct as f64 / truth.len() as f64)
}

/// The mean squared error over all outputs and objects: Σ (y − t)² / (objects × classes),
/// with one-hot targets t. (Training minimises ½ Σ (y − t)² per object; this is the paper's
/// reported MSE, without the ½ and averaged over the outputs too.)
pub fn mse<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<f64, MlpError> {
    let truth = truth(labels, classes, scores)?;
    let mut sum = 0.0;
    for (t, row) in truth.iter().zip(scores.rows()) {
        for (j, &y) in row.iter().enumerate() {
            let target = if *t == Some(j) { 1.0 } else { 0.0 };
            sum += (y - target) * (y - target);
        }
    }
    Ok(sum / (scores.nrows() * scores.ncols()) as f64)
}

/// Counts of (true class, predicted class).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfusionMatrix {
    /// Row i, column j: objects of class `classes[i]` predicted as `classes[j]`.
    pub counts: Array2<usize>,
    /// Entry j: objects whose true label is not a class, predicted as `classes[j]`.
    pub unknown: Vec<usize>,
}

impl ConfusionMatrix {
    /// Objects counted, including those of unknown classes.
    pub fn total(&self) -> usize {
        self.counts.sum() + self.unknown.iter().sum::<usize>()
    }

    /// Objects on the diagonal (correctly classified).
    pub fn correct(&self) -> usize {
        self.counts.diag().sum()
    }
}

/// The confusion matrix: rows are true classes, columns predicted ones (argmax), both in the
/// order of `classes`.
pub fn confusion_matrix<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<ConfusionMatrix, MlpError> {
    let truth = truth(labels, classes, scores)?;
    let k = classes.len();
    let mut counts = Array2::zeros((k, k));
    let mut unknown = vec![0; k];
    for (t, row) in truth.iter().zip(scores.rows()) {
        let p = argmax(row.view());
        match t {
            Some(t) => counts[[*t, p]] += 1,
            None => unknown[p] += 1,
        }
    }
    Ok(ConfusionMatrix { counts, unknown })
}

/// Per class, the share of its objects predicted as that class (its recall); None for a class
/// with no objects.
pub fn per_class_accuracy<L: AsRef<str>, C: AsRef<str>>(
    labels: &[L],
    classes: &[C],
    scores: ArrayView2<'_, f64>,
) -> Result<Vec<Option<f64>>, MlpError> {
    let m = confusion_matrix(labels, classes, scores)?;
    Ok(m.counts
        .rows()
        .into_iter()
        .enumerate()
        .map(|(i, row)| {
            let n = row.sum();
            (n > 0).then(|| row[i] as f64 / n as f64)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use ndarray::array;

    use super::*;

    const CLASSES: [&str; 2] = ["a", "b"];

    #[test]
    fn boundary_constraint_needs_both_sides() {
        let one = |row: [f64; 2], b: f64| {
            let scores = Array2::from_shape_vec((1, 2), row.to_vec()).expect("shape");
            boundary_accuracy(&["a"], &CLASSES, scores.view(), b).expect("evaluates")
        };
        assert_eq!(one([0.85, 0.1], 0.2), 1.0, "0.85 ≥ 0.8 and 0.1 ≤ 0.2");
        assert_eq!(one([0.85, 0.1], 0.1), 0.0, "0.85 < 0.9");
        assert_eq!(one([0.95, 0.3], 0.2), 0.0, "the other output 0.3 > 0.2");
        assert_eq!(one([0.95, 0.3], 0.3), 1.0);
        assert_eq!(one([0.8, 0.2], 0.2), 1.0, "bounds are inclusive");
        assert!(meets_boundary(array![0.05, 0.95].view(), 1, 0.1));
        let scores = array![[0.85, 0.1], [0.95, 0.3], [0.1, 0.9], [0.9, 0.05]];
        let labels = ["a", "a", "b", "zzz"];
        let acc = boundary_accuracy(&labels, &CLASSES, scores.view(), 0.2).expect("evaluates");
        assert_eq!(acc, 0.5, "2 of 4: the unknown label counts as wrong");
        assert!(boundary_accuracy(&labels, &CLASSES, scores.view(), 1.5).is_err());
    }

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
    fn confusion_matrix_rows_are_truth() {
        let classes = ["a", "b", "c"];
        let scores = array![
            [0.9, 0.1, 0.0], // a → a
            [0.1, 0.8, 0.0], // a → b
            [0.1, 0.8, 0.3], // b → b
            [0.1, 0.2, 0.7], // c → c
            [0.6, 0.2, 0.1], // c → a
            [0.0, 0.0, 0.9], // ? → c
        ];
        let labels = ["a", "a", "b", "c", "c", "?"];
        let m = confusion_matrix(&labels, &classes, scores.view()).expect("evaluates");
        assert_eq!(m.counts, array![[1, 1, 0], [0, 1, 0], [1, 0, 1]]);
        assert_eq!(m.unknown, vec![0, 0, 1]);
        assert_eq!((m.total(), m.correct()), (6, 3));
        let per = per_class_accuracy(&labels, &classes, scores.view()).expect("evaluates");
        assert_eq!(per, vec![Some(0.5), Some(1.0), Some(0.5)]);
        let per = per_class_accuracy(&["a"], &classes, array![[1.0, 0.0, 0.0]].view())
            .expect("evaluates");
        assert_eq!(per, vec![Some(1.0), None, None]);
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
