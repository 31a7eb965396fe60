//! The comparative study (DESIGN.md 2.10): R repetitions of a stratified 75 % / 25 % split
//! with seeds 0 … R−1 (or, with [`Protocol::Cv`], the K folds of a stratified k-fold), every method — a feature set and a classifier — fitted on the training
//! part only, scores as mean ± sd over the repetitions (the Table I analogue), per-class
//! accuracy, the corrected resampled t-test between methods, and across several datasets
//! Friedman's test with the Nemenyi critical difference.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

use dfr_core::Split;
use dfr_host::evaluation::{Evaluation, Scored};
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::{stratified_folds, stratified_split};
use dfr_store::Workspace;
use rayon::prelude::*;
use serde_json::{Value, json};

use crate::error::{Context as _, Result, bail};
use crate::features::{Classifier, FeatureOptions, Features, FitSpec, fit_and_score};
use crate::progress::Progress;
use crate::statistics::{Friedman, TTest, corrected_resampled_t_test, friedman};

/// One method of a study: a feature set and the classifier fitted on it.
#[derive(Debug, Clone)]
pub struct Method {
    /// The feature set.
    pub features: Features,
    /// The classifier.
    pub classifier: Classifier,
    /// The key its results are under: the feature set's name, or `FEATURES/CLASSIFIER` when
    /// the classifiers were chosen.
    pub key: String,
}

/// How a study resamples a dataset into train and test parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Protocol {
    /// The request's `reps` stratified hold-out splits with seeds 0 … R−1, each holding out
    /// `test_share` of every class.
    Holdout,
    /// Stratified k-fold with this many folds (the objects dealt by [`stratified_folds`] with
    /// seed 0): every object is tested exactly once. Fold *i* is repetition *i* (and the
    /// classifier's seed).
    Cv {
        /// The number of folds K.
        folds: u64,
    },
}

impl Protocol {
    /// The protocol as the study's JSON records it.
    pub fn to_json(self, request: &StudyRequest) -> Value {
        match self {
            Protocol::Holdout => {
                json!({"kind": "holdout", "reps": request.reps, "test_share": request.test_share})
            }
            Protocol::Cv { folds } => json!({"kind": "cv", "folds": folds, "seed": 0}),
        }
    }
}

/// What a study runs.
#[derive(Debug, Clone)]
pub struct StudyRequest {
    /// The dataset(s); with several, methods are also ranked across them (Friedman).
    pub datasets: Vec<String>,
    /// Repetitions (seeds 0 … R−1).
    pub reps: u64,
    /// The feature sets, in order (duplicates dropped).
    pub features: Vec<Features>,
    /// The classifiers (each fitted on every feature set).
    pub classifiers: Vec<Classifier>,
    /// Whether the classifiers were chosen: the results are then keyed `FEATURES/CLASSIFIER`.
    pub keyed_by_classifier: bool,
    /// Hidden-layer candidates (empty: each feature set's default); several are swept on an
    /// inner validation split of each repetition's training part.
    pub hidden: Vec<String>,
    /// The share of each class held out for testing.
    pub test_share: f64,
    /// The stock stages' parameters.
    pub options: FeatureOptions,
}

impl StudyRequest {
    /// The methods, in order: each feature set with each classifier.
    pub fn methods(&self) -> Vec<Method> {
        let mut seen = Vec::new();
        let mut out = Vec::new();
        for f in &self.features {
            for c in &self.classifiers {
                let key = if self.keyed_by_classifier {
                    format!("{}/{}", f.name(), c.name)
                } else {
                    f.name().to_string()
                };
                if !seen.contains(&key) {
                    seen.push(key.clone());
                    out.push(Method { features: f.clone(), classifier: c.clone(), key });
                }
            }
        }
        out
    }
}

/// One repetition of one feature set, scored on its test part.
#[derive(Debug)]
pub struct Repetition {
    /// The method's key.
    pub method: String,
    /// The split's (and the classifier's) seed.
    pub seed: u64,
    /// The hidden layers used (chosen by the sweep when there was one).
    pub hidden: String,
    /// Each swept candidate with its inner validation accuracy.
    pub sweep: Sweep,
    /// Scores on the test part.
    pub eval: Evaluation,
    /// The test objects' ids and outputs (in the order the classifier gave them).
    pub predictions: Vec<(String, Scored)>,
    /// The MLP's layer sizes (inputs, hidden…, outputs).
    pub layers: Vec<usize>,
    /// The resolved parameters of every stage.
    pub parameters: Value,
    /// Seconds to fit and score.
    pub seconds: f64,
}

/// A study of one dataset: every repetition of every feature set.
#[derive(Debug)]
pub struct Study {
    /// The dataset.
    pub dataset: String,
    /// The methods' keys, in the order asked.
    pub methods: Vec<String>,
    /// Repetitions (or folds) per feature set.
    pub reps: u64,
    /// How the dataset was resampled.
    pub protocol: Protocol,
    /// The protocol as JSON (`{"kind": "holdout", "reps", "test_share"}` or
    /// `{"kind": "cv", "folds", "seed"}`).
    pub protocol_json: Value,
    /// Objects in each split's train and test parts (seed 0).
    pub sizes: (usize, usize),
    /// The classes, in output order.
    pub classes: Vec<String>,
    /// Repetitions by method, in seed order.
    pub repetitions: BTreeMap<String, Vec<Repetition>>,
    /// Wall-clock seconds of the study.
    pub seconds: f64,
}

/// Mean and sample standard deviation.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = if xs.len() > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (xs.len() - 1) as f64
    } else {
        0.0
    };
    (mean, var.sqrt())
}

impl Study {
    /// One metric of a feature set's repetitions, in seed order.
    pub fn metric(&self, set: &str, metric: impl Fn(&Repetition) -> f64) -> Vec<f64> {
        self.repetitions.get(set).map(|r| r.iter().map(metric).collect()).unwrap_or_default()
    }

    /// The corrected resampled t-test of accuracy between every two feature sets. Hold-out:
    /// Nadeau & Bengio's correction with the split's n_test / n_train. K-fold: the same test
    /// with n_test / n_train = 1 / (K − 1), as the correction's derivation (the training sets
    /// overlap) holds for the folds of one k-fold too (Bouckaert & Frank 2004 recommend it for
    /// cross-validation), with K − 1 degrees of freedom.
    pub fn t_tests(&self) -> Vec<(String, String, TTest)> {
        let accuracy = |set: &str| self.metric(set, |r| r.eval.accuracy);
        let (test, train) = match self.protocol {
            Protocol::Holdout => (self.sizes.1, self.sizes.0),
            Protocol::Cv { folds } => (1, folds.saturating_sub(1) as usize),
        };
        let mut out = Vec::new();
        for (i, a) in self.methods.iter().enumerate() {
            for b in &self.methods[i + 1..] {
                if let Some(t) = corrected_resampled_t_test(&accuracy(a), &accuracy(b), test, train)
                {
                    out.push((a.clone(), b.clone(), t));
                }
            }
        }
        out
    }

    /// Each class's accuracy over the repetitions of a feature set: (mean, sd) in class order.
    pub fn class_accuracy(&self, set: &str) -> Vec<(f64, f64)> {
        let reps = self.repetitions.get(set).map(Vec::as_slice).unwrap_or(&[]);
        (0..self.classes.len())
            .map(|k| {
                let xs: Vec<f64> = reps
                    .iter()
                    .filter_map(|r| r.eval.class_accuracy().get(k).copied().flatten())
                    .collect();
                mean_sd(&xs)
            })
            .collect()
    }

    /// The study as the JSON object of DESIGN.md section 7 (and more).
    pub fn to_json(&self) -> Value {
        let mut results = serde_json::Map::new();
        for set in &self.methods {
            let m = |f: fn(&Repetition) -> f64| mean_sd(&self.metric(set, f));
            let (acc, acc_sd) = m(|r| r.eval.accuracy);
            let (b1, b1_sd) = m(|r| r.eval.boundary_01);
            let (b2, b2_sd) = m(|r| r.eval.boundary_02);
            let (mse, mse_sd) = m(|r| r.eval.mse);
            let (inputs, _) = m(|r| r.layers.first().copied().unwrap_or(0) as f64);
            let (hidden, _) = m(|r| r.layers.get(1).copied().unwrap_or(0) as f64);
            let class_accuracy: serde_json::Map<String, Value> = self
                .classes
                .iter()
                .zip(self.class_accuracy(set))
                .map(|(c, (mean, sd))| (c.clone(), json!({"mean": mean, "std": sd})))
                .collect();
            let cv = matches!(self.protocol, Protocol::Cv { .. });
            let reps: Vec<Value> = self.repetitions.get(set).map_or(Vec::new(), |reps| {
                reps.iter()
                    .map(|r| {
                        let mut entry = json!({
                            "seed": r.seed, "accuracy": r.eval.accuracy,
                            "test_objects": r.predictions.iter().map(|(id, _)| id).collect::<Vec<_>>(),
                            "boundary_0.1": r.eval.boundary_01, "boundary_0.2": r.eval.boundary_02,
                            "mse": r.eval.mse, "layers": r.layers, "hidden_spec": r.hidden,
                            "sweep": r.sweep.iter().map(|(h, a)| json!({"hidden": h, "validation_accuracy": a})).collect::<Vec<_>>(),
                            "seconds": r.seconds, "confusion": r.eval.confusion,
                        });
                        if cv {
                            entry["fold"] = json!(r.seed);
                        }
                        entry
                    })
                    .collect()
            });
            results.insert(
                set.clone(),
                json!({
                    "accuracy_mean": acc, "accuracy_std": acc_sd,
                    "boundary_0.1_mean": b1, "boundary_0.1_std": b1_sd,
                    "boundary_0.2_mean": b2, "boundary_0.2_std": b2_sd,
                    "mse_mean": mse, "mse_std": mse_sd,
                    "inputs": inputs, "hidden": hidden,
                    "seconds": self.metric(set, |r| r.seconds).iter().sum::<f64>(),
                    "class_accuracy": class_accuracy,
                    (if cv { "folds" } else { "repetitions" }): reps,
                }),
            );
        }
        let t_tests: Vec<Value> = self
            .t_tests()
            .iter()
            .map(|(a, b, t)| {
                json!({"a": a, "b": b, "metric": "accuracy",
                       "mean_difference": t.mean_difference, "t": finite(t.t), "df": t.df, "p": t.p})
            })
            .collect();
        json!({
            "dataset": self.dataset, "reps": self.reps, "protocol": self.protocol_json,
            "classes": self.classes,
            "train_objects": self.sizes.0, "test_objects": self.sizes.1,
            "results": results, "t_tests": t_tests, "seconds": self.seconds,
        })
    }
}

/// A number for JSON: ±∞ (a t statistic with no variance) as ±1e308.
fn finite(x: f64) -> f64 {
    x.clamp(-f64::MAX, f64::MAX)
}

/// Each swept hidden-layer candidate with its inner validation accuracy.
type Sweep = Vec<(String, f64)>;

/// The hidden layers for one repetition: the only candidate, or the one with the best accuracy
/// on an inner stratified split of the training part (the test part stays unseen).
fn choose_hidden(
    plugins: &Discovery,
    file: &Path,
    objects: &[(String, String)],
    split: &HashMap<String, Split>,
    candidates: &[String],
    spec: &FitSpec,
    test_share: f64,
) -> Result<(Option<String>, Sweep)> {
    match candidates {
        [] => return Ok((None, Vec::new())),
        [only] => return Ok((Some(only.clone()), Vec::new())),
        _ => {}
    }
    let train: Vec<(String, String)> =
        objects.iter().filter(|(id, _)| split.get(id) == Some(&Split::Train)).cloned().collect();
    let inner = Arc::new(
        stratified_split(&train, test_share, spec.seed)
            .context("the inner validation split of the training part")?,
    );
    let mut sweep = Vec::new();
    for hidden in candidates {
        let candidate = FitSpec { hidden: Some(hidden.clone()), ..spec.clone() };
        let fitted = fit_and_score(plugins, file, inner.clone(), &candidate)
            .with_context(|| format!("hidden '{hidden}' on the validation split"))?;
        sweep.push((hidden.clone(), fitted.eval.accuracy));
    }
    let best = sweep
        .iter()
        .fold(None::<&(String, f64)>, |best, c| match best {
            Some(b) if b.1 >= c.1 => Some(b),
            _ => Some(c),
        })
        .map(|b| b.0.clone());
    Ok((best, sweep))
}

/// Runs the protocol on one dataset.
fn study_one(
    plugins: &Discovery,
    request: &StudyRequest,
    name: &str,
    file: &Path,
    objects: &[(String, String)],
    protocol: Protocol,
    progress: &dyn Progress,
) -> Result<Study> {
    let splits: Vec<Arc<HashMap<String, Split>>> = match protocol {
        Protocol::Holdout => (0..request.reps)
            .map(|seed| {
                stratified_split(objects, request.test_share, seed)
                    .map(Arc::new)
                    .with_context(|| format!("dataset '{name}'"))
            })
            .collect::<Result<_>>()?,
        Protocol::Cv { folds } => stratified_folds(objects, folds as usize, 0)
            .with_context(|| format!("dataset '{name}'"))?
            .into_iter()
            .map(Arc::new)
            .collect(),
    };
    let reps = splits.len() as u64;
    let sizes = splits.first().map_or((0, 0), |s| {
        let test = s.values().filter(|&&x| x == Split::Test).count();
        (s.len() - test, test)
    });
    let methods = request.methods();
    let jobs: Vec<(&Method, u64)> =
        methods.iter().flat_map(|m| (0..reps).map(move |r| (m, r))).collect();
    let started = std::time::Instant::now();
    progress.start(&format!("{name}: fitting"), Some(jobs.len() as u64), "fits");
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Repetition>> = jobs
        .par_iter()
        .map(|&(method, seed)| {
            let split = &splits[seed as usize];
            let spec = FitSpec {
                features: method.features.clone(),
                options: request.options.clone(),
                classifier: method.classifier.clone(),
                hidden: None,
                seed,
            };
            let part = if protocol == Protocol::Holdout { "repetition" } else { "fold" };
            let context = || format!("{name}: {} {part} {seed}", method.key);
            let (hidden, sweep) = choose_hidden(
                plugins,
                file,
                objects,
                split,
                &request.hidden,
                &spec,
                request.test_share,
            )
            .with_context(context)?;
            let hidden = hidden.unwrap_or_else(|| method.features.default_hidden().to_string());
            let spec = FitSpec { hidden: Some(hidden.clone()), ..spec };
            let fitted = fit_and_score(plugins, file, split.clone(), &spec).with_context(context);
            let done = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress.advance(done as u64);
            let fitted = fitted?;
            progress.step(&format!(
                "{name}: fitted {} seed {seed} ({done} of {}): accuracy {:.1} % in {:.2} s",
                method.key,
                jobs.len(),
                100.0 * fitted.eval.accuracy,
                fitted.seconds
            ));
            Ok(Repetition {
                method: method.key.clone(),
                seed,
                hidden,
                sweep,
                parameters: fitted.chain.catalog_json().1,
                eval: fitted.eval,
                predictions: fitted.predictions,
                layers: fitted.layers,
                seconds: fitted.seconds,
            })
        })
        .collect();
    progress.finish();
    let mut repetitions: BTreeMap<String, Vec<Repetition>> = BTreeMap::new();
    let mut classes = Vec::new();
    for r in results {
        let r = r?;
        if classes.is_empty() {
            classes = r.eval.classes.clone();
        }
        repetitions.entry(r.method.clone()).or_default().push(r);
    }
    for reps in repetitions.values_mut() {
        reps.sort_by_key(|r| r.seed);
    }
    Ok(Study {
        dataset: name.to_string(),
        methods: methods.into_iter().map(|m| m.key).collect(),
        reps,
        protocol,
        protocol_json: protocol.to_json(request),
        sizes,
        classes,
        repetitions,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Friedman's test over the studies' mean accuracies (methods in `methods` order).
pub fn rank_across(studies: &[Study], methods: &[String]) -> Option<Friedman> {
    let scores: Vec<Vec<f64>> = studies
        .iter()
        .map(|s| methods.iter().map(|f| mean_sd(&s.metric(f, |r| r.eval.accuracy)).0).collect())
        .collect();
    friedman(&scores)
}

/// A finished study of one or more datasets.
#[derive(Debug)]
pub struct Studies {
    /// One study per dataset, in order.
    pub studies: Vec<Study>,
    /// The methods' keys, in order.
    pub methods: Vec<String>,
    /// Friedman's test across the datasets (with several).
    pub ranking: Option<Friedman>,
}

impl Studies {
    /// The JSON `--json` prints: one study's object, or `{"studies": […], "friedman": …}`.
    pub fn to_json(&self) -> Value {
        if let [one] = self.studies.as_slice() {
            return one.to_json();
        }
        json!({
            "studies": self.studies.iter().map(Study::to_json).collect::<Vec<_>>(),
            "feature_sets": self.methods,
            "friedman": self.ranking,
        })
    }
}

/// Runs the study on every dataset of the request with the repeated hold-out; `each` is told
/// of every study as it ends (so a caller can show it before the next dataset's starts).
pub async fn run_study(
    ws: &Workspace,
    plugins: &Discovery,
    request: &StudyRequest,
    progress: &dyn Progress,
    each: &mut dyn FnMut(&Study),
) -> Result<Studies> {
    run_study_with(ws, plugins, request, Protocol::Holdout, progress, each).await
}

/// [`run_study`] with the resampling protocol chosen: the repeated hold-out or k-fold.
pub async fn run_study_with(
    ws: &Workspace,
    plugins: &Discovery,
    request: &StudyRequest,
    protocol: Protocol,
    progress: &dyn Progress,
    each: &mut dyn FnMut(&Study),
) -> Result<Studies> {
    match protocol {
        Protocol::Holdout if request.reps == 0 => bail!("--reps must be at least 1"),
        Protocol::Cv { folds } if folds < 2 => {
            bail!("--cv needs at least 2 folds, got {folds}")
        }
        _ => {}
    }
    for c in &request.classifiers {
        c.check(plugins)?;
    }
    let mut inputs = Vec::new();
    for name in &request.datasets {
        inputs.push((name.clone(), ws.dataset_file(name).await?, ws.objects(name).await?));
    }
    let mut studies = Vec::new();
    for (name, file, objects) in &inputs {
        let study = study_one(plugins, request, name, file, objects, protocol, progress)?;
        each(&study);
        studies.push(study);
    }
    let methods: Vec<String> = request.methods().into_iter().map(|m| m.key).collect();
    let ranking = (studies.len() > 1).then(|| rank_across(&studies, &methods)).flatten();
    Ok(Studies { studies, methods, ranking })
}

/// `mean ± sd` in percent.
pub fn pct(xs: &[f64]) -> String {
    let (m, s) = mean_sd(xs);
    format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * s)
}

/// The Table I analogue's rows: features, inputs, hidden, b = 0.1, b = 0.2, accuracy, MSE.
pub fn table_rows(study: &Study) -> Vec<Vec<String>> {
    study
        .methods
        .iter()
        .map(|set| {
            let (mse, mse_sd) = mean_sd(&study.metric(set, |r| r.eval.mse));
            let size = |i: usize| {
                mean_sd(&study.metric(set, |r| r.layers.get(i).copied().unwrap_or(0) as f64)).0
            };
            vec![
                set.clone(),
                format!("{:.0}", size(0)),
                format!("{:.0}", size(1)),
                pct(&study.metric(set, |r| r.eval.boundary_01)),
                pct(&study.metric(set, |r| r.eval.boundary_02)),
                pct(&study.metric(set, |r| r.eval.accuracy)),
                format!("{mse:.3} ± {mse_sd:.3}"),
            ]
        })
        .collect()
}

/// The Table I analogue's header.
pub const TABLE_HEADER: [&str; 7] =
    ["features", "inputs", "hidden", "b = 0.1 (%)", "b = 0.2 (%)", "accuracy (%)", "MSE"];
