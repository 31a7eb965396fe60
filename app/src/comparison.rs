//! A study's comparisons as every front end shows them beside the Table I analogue: each
//! class's accuracy per method, and each method against the first (the baseline) with the
//! corrected resampled t-test, marked as Weka's Experimenter marks it.

use crate::statistics::Friedman;
use crate::study::{Protocol, Study};

/// The significance level of the marks.
pub const ALPHA: f64 = 0.05;

/// A method against the study's first: the difference in accuracy and the test of it, signed
/// so that a positive difference means `method` is the more accurate.
#[derive(Debug, Clone, PartialEq)]
pub struct Versus {
    /// The method compared.
    pub method: String,
    /// The study's first method.
    pub base: String,
    /// Mean accuracy of `method` minus that of `base`, in percentage points.
    pub difference_pp: f64,
    /// The t statistic, with the same sign as the difference.
    pub t: f64,
    /// The two-sided p-value.
    pub p: f64,
}

impl Versus {
    /// Weka's mark: `v better` or `* worse` when the difference is significant at [`ALPHA`],
    /// else nothing.
    pub fn mark(&self) -> &'static str {
        match (self.p < ALPHA, self.difference_pp > 0.0) {
            (true, true) => "v better",
            (true, false) => "* worse",
            (false, _) => "",
        }
    }
}

/// Every other method against the study's first, in the study's order.
pub fn against_first(study: &Study) -> Vec<Versus> {
    let Some(base) = study.methods.first() else { return Vec::new() };
    study
        .t_tests()
        .into_iter()
        .filter(|(a, _, _)| a == base)
        .map(|(a, b, t)| Versus {
            method: b,
            base: a,
            difference_pp: -100.0 * t.mean_difference,
            t: -t.t,
            p: t.p,
        })
        .collect()
}

/// Each class's accuracy per method, `mean ± sd` in percent with `decimals` decimals: the
/// header (`class`, then the methods) and one row per class.
pub fn class_accuracy_rows(study: &Study, decimals: usize) -> (Vec<String>, Vec<Vec<String>>) {
    let mut header = vec!["class".to_string()];
    header.extend(study.methods.iter().cloned());
    let per_method: Vec<Vec<(f64, f64)>> =
        study.methods.iter().map(|m| study.class_accuracy(m)).collect();
    let rows = study
        .classes
        .iter()
        .enumerate()
        .map(|(k, class)| {
            let mut row = vec![class.clone()];
            row.extend(per_method.iter().map(|accuracy| {
                accuracy.get(k).map_or(String::new(), |(m, sd)| {
                    format!("{:.decimals$} ± {:.decimals$}", 100.0 * m, 100.0 * sd)
                })
            }));
            row
        })
        .collect();
    (header, rows)
}

/// What a study was, in one sentence: the dataset, the protocol with its train and test sizes,
/// what the figures are (mean ± sd over what), and how long it took.
pub fn caption(study: &Study) -> String {
    let (train, test) = study.sizes;
    let protocol = match study.protocol {
        Protocol::Cv { folds } => format!(
            "stratified {folds}-fold cross-validation ({train} train, {test} test objects in \
             fold 0; mean ± sd over the folds)"
        ),
        Protocol::Holdout => {
            let total = (train + test).max(1) as f64;
            format!(
                "{} repetitions of a stratified {:.0} % / {:.0} % split ({train} train, {test} \
                 test objects; mean ± sd on the test part)",
                study.reps,
                100.0 * train as f64 / total,
                100.0 * test as f64 / total
            )
        }
    };
    format!("{}: {protocol}, {:.1} s", study.dataset, study.seconds)
}

/// The ranking test across datasets in one sentence: Friedman's χ², Iman–Davenport's F and
/// Nemenyi's critical difference (which its table gives for at most 10 methods).
pub fn friedman_line(f: &Friedman) -> String {
    let cd = f
        .critical_difference
        .map_or("n/a (more than 10 feature sets)".into(), |cd| format!("{cd:.3}"));
    format!(
        "Friedman χ² = {:.3} (p = {:.4}), Iman–Davenport F = {:.3} (p = {:.4}); Nemenyi critical \
         difference at α = 0.05: {cd}",
        f.chi_square, f.p_chi_square, f.f, f.p_f
    )
}

#[cfg(test)]
mod tests {
    use dfr_host::evaluation::{Scored, evaluate};
    use serde_json::json;

    use super::*;
    use crate::study::Repetition;

    /// A study of two methods over three splits of four objects (classes a and b): `raw`
    /// predicts one object of each class right, `dfr` every object but in the last split.
    fn study() -> Study {
        let classes = vec!["a".to_string(), "b".to_string()];
        let scored = |label: &str, predicted: &str| Scored {
            label: label.into(),
            predicted: predicted.into(),
            outputs: vec![0.5, 0.5],
        };
        let rep = |method: &str, seed: u64, right: bool| {
            let wrong = if right { ["a", "b"] } else { ["b", "a"] };
            let predictions =
                [scored("a", "a"), scored("a", wrong[0]), scored("b", "b"), scored("b", wrong[1])];
            Repetition {
                method: method.into(),
                seed,
                hidden: "0.5i".into(),
                sweep: Vec::new(),
                eval: evaluate(&predictions, &classes),
                predictions: Vec::new(),
                layers: Vec::new(),
                parameters: json!({}),
                seconds: 0.0,
            }
        };
        let repetitions = [("raw", 3), ("dfr", 2)]
            .into_iter()
            .map(|(m, from)| {
                (m.to_string(), (0..3).map(|s| rep(m, s, s < from && m == "dfr")).collect())
            })
            .collect();
        Study {
            dataset: "d".into(),
            methods: vec!["raw".into(), "dfr".into()],
            reps: 3,
            protocol: Protocol::Holdout,
            protocol_json: json!({}),
            sizes: (12, 4),
            classes,
            repetitions,
            seconds: 0.0,
        }
    }

    #[test]
    fn each_class_is_a_row_and_each_method_a_column() {
        let (header, rows) = class_accuracy_rows(&study(), 1);
        assert_eq!(header, ["class", "raw", "dfr"]);
        assert_eq!(rows, [["a", "50.0 ± 0.0", "83.3 ± 28.9"], ["b", "50.0 ± 0.0", "83.3 ± 28.9"]]);
        assert_eq!(class_accuracy_rows(&study(), 0).1[0][1], "50 ± 0");
    }

    #[test]
    fn the_caption_says_the_protocol_and_its_sizes() {
        let mut s = study();
        assert_eq!(
            caption(&s),
            "d: 3 repetitions of a stratified 75 % / 25 % split (12 train, 4 test objects; mean \
             ± sd on the test part), 0.0 s"
        );
        s.protocol = Protocol::Cv { folds: 4 };
        assert!(caption(&s).starts_with("d: stratified 4-fold cross-validation (12 train"));
    }

    #[test]
    fn every_method_is_compared_with_the_first_signed_by_its_own_gain() {
        let versus = against_first(&study());
        assert_eq!(versus.len(), 1);
        let v = &versus[0];
        assert_eq!((v.method.as_str(), v.base.as_str()), ("dfr", "raw"));
        assert!((v.difference_pp - 100.0 / 3.0).abs() < 1e-9, "{}", v.difference_pp);
        assert!(v.t > 0.0, "{}", v.t);
    }

    #[test]
    fn a_significant_gain_is_better_and_a_loss_worse() {
        let v = |d: f64, p: f64| Versus {
            method: "dfr".into(),
            base: "raw".into(),
            difference_pp: d,
            t: d,
            p,
        };
        assert_eq!(v(12.0, 0.01).mark(), "v better");
        assert_eq!(v(-12.0, 0.01).mark(), "* worse");
        assert_eq!(v(12.0, 0.2).mark(), "");
        assert_eq!(v(-1.0, ALPHA).mark(), "", "p must be below α");
    }
}
