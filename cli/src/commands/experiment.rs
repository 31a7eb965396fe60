//! `dfr experiment DATASET…`: the paper's protocol (DESIGN.md 2.10) — R repetitions of a
//! stratified 75 % / 25 % split with seeds 0 … R−1, every feature set fitted on the training
//! part only, an MLP on each, scores as mean ± sd over the repetitions (the Table I analogue),
//! per-class accuracy, the corrected resampled t-test between feature sets, and across several
//! datasets Friedman's test with the Nemenyi critical difference.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context as _, bail};
use clap::Args;
use dfr_core::Split;
use dfr_host::evaluation::{Evaluation, Scored};
use dfr_host::plugin_host::Discovery;
use dfr_host::protocol::stratified_split;
use dfr_core::statistics::{Friedman, TTest, corrected_resampled_t_test, friedman};
use rayon::prelude::*;
use serde_json::{Value, json};

use super::Context;
use super::model::{FeatureSet, FitSpec, TrainingOptions, fit_and_score};
use super::report;
use crate::output;

/// Options of `dfr experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// The dataset(s); with several, feature sets are also ranked across them (Friedman).
    #[arg(required = true)]
    datasets: Vec<String>,
    /// Repetitions (seeds 0 … R−1).
    #[arg(long, default_value_t = 10)]
    reps: u64,
    /// Feature sets, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "raw,pca,dfr,dfr+raw,summary,summary+raw")]
    features: Vec<FeatureSet>,
    /// Hidden layers for every feature set (default: the paper's ratios, half the inputs for
    /// raw and PCA, 0.7 × inputs for the dFr sets), e.g. `60`, `60,30` or `0.7i`. Repeat it to
    /// sweep: each repetition picks the candidate with the best accuracy on an inner stratified
    /// validation split of its training part, never on its test part.
    #[arg(long)]
    hidden: Vec<String>,
    /// The share of each class held out for testing.
    #[arg(long, default_value_t = 0.25)]
    test_share: f64,
    #[command(flatten)]
    training: TrainingOptions,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
    /// Also write the study to this folder: Markdown, CSV, JSON, each repetition's predictions
    /// (tsml-eval's layout) and plots. The folder must not exist or be empty.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
}

/// One repetition of one feature set, scored on its test part.
#[derive(Debug)]
pub struct Repetition {
    /// The feature set.
    pub features: FeatureSet,
    /// The split's (and the MLP's) seed.
    pub seed: u64,
    /// The hidden layers used (chosen by the sweep when there was one).
    pub hidden: String,
    /// Each swept candidate with its inner validation accuracy.
    pub sweep: Vec<(String, f64)>,
    /// Scores on the test part.
    pub eval: Evaluation,
    /// The test objects' ids and outputs.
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
    /// The feature sets, in the order asked.
    pub features: Vec<FeatureSet>,
    /// Repetitions per feature set.
    pub reps: u64,
    /// Objects in each split's train and test parts (seed 0).
    pub sizes: (usize, usize),
    /// The classes, in output order.
    pub classes: Vec<String>,
    /// Repetitions by feature set, in seed order.
    pub repetitions: BTreeMap<FeatureSet, Vec<Repetition>>,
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
    pub fn metric(&self, set: FeatureSet, metric: impl Fn(&Repetition) -> f64) -> Vec<f64> {
        self.repetitions.get(&set).map(|r| r.iter().map(metric).collect()).unwrap_or_default()
    }

    /// The corrected resampled t-test of accuracy between every two feature sets.
    pub fn t_tests(&self) -> Vec<(FeatureSet, FeatureSet, TTest)> {
        let accuracy = |set| self.metric(set, |r| r.eval.accuracy);
        let mut out = Vec::new();
        for (i, &a) in self.features.iter().enumerate() {
            for &b in &self.features[i + 1..] {
                let (test, train) = (self.sizes.1, self.sizes.0);
                if let Some(t) = corrected_resampled_t_test(&accuracy(a), &accuracy(b), test, train)
                {
                    out.push((a, b, t));
                }
            }
        }
        out
    }

    /// Each class's accuracy over the repetitions of a feature set: (mean, sd) in class order.
    pub fn class_accuracy(&self, set: FeatureSet) -> Vec<(f64, f64)> {
        let reps = self.repetitions.get(&set).map(Vec::as_slice).unwrap_or(&[]);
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
        for &set in &self.features {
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
            let reps: Vec<Value> = self.repetitions.get(&set).map_or(Vec::new(), |reps| {
                reps.iter()
                    .map(|r| {
                        json!({
                            "seed": r.seed, "accuracy": r.eval.accuracy,
                            "boundary_0.1": r.eval.boundary_01, "boundary_0.2": r.eval.boundary_02,
                            "mse": r.eval.mse, "layers": r.layers, "hidden_spec": r.hidden,
                            "sweep": r.sweep.iter().map(|(h, a)| json!({"hidden": h, "validation_accuracy": a})).collect::<Vec<_>>(),
                            "seconds": r.seconds, "confusion": r.eval.confusion,
                        })
                    })
                    .collect()
            });
            results.insert(
                set.name().to_string(),
                json!({
                    "accuracy_mean": acc, "accuracy_std": acc_sd,
                    "boundary_0.1_mean": b1, "boundary_0.1_std": b1_sd,
                    "boundary_0.2_mean": b2, "boundary_0.2_std": b2_sd,
                    "mse_mean": mse, "mse_std": mse_sd,
                    "inputs": inputs, "hidden": hidden,
                    "seconds": self.metric(set, |r| r.seconds).iter().sum::<f64>(),
                    "class_accuracy": class_accuracy,
                    "repetitions": reps,
                }),
            );
        }
        let t_tests: Vec<Value> = self
            .t_tests()
            .iter()
            .map(|(a, b, t)| {
                json!({"a": a.name(), "b": b.name(), "metric": "accuracy",
                       "mean_difference": t.mean_difference, "t": finite(t.t), "df": t.df, "p": t.p})
            })
            .collect();
        json!({
            "dataset": self.dataset, "reps": self.reps, "classes": self.classes,
            "train_objects": self.sizes.0, "test_objects": self.sizes.1,
            "results": results, "t_tests": t_tests, "seconds": self.seconds,
        })
    }
}

/// A number for JSON: ±∞ (a t statistic with no variance) as ±1e308.
fn finite(x: f64) -> f64 {
    x.clamp(-f64::MAX, f64::MAX)
}

/// The hidden layers for one repetition: the only candidate, or the one with the best accuracy
/// on an inner stratified split of the training part (the test part stays unseen).
#[allow(clippy::too_many_arguments)]
fn choose_hidden(
    plugins: &Discovery,
    file: &Path,
    objects: &[(String, String)],
    split: &HashMap<String, Split>,
    candidates: &[String],
    spec: &FitSpec,
    test_share: f64,
) -> anyhow::Result<(String, Vec<(String, f64)>)> {
    if let [only] = candidates {
        return Ok((only.clone(), Vec::new()));
    }
    let train: Vec<(String, String)> =
        objects.iter().filter(|(id, _)| split.get(id) == Some(&Split::Train)).cloned().collect();
    let inner = Arc::new(
        stratified_split(&train, test_share, spec.seed)
            .context("the inner validation split of the training part")?,
    );
    let mut sweep = Vec::new();
    for hidden in candidates {
        let candidate = FitSpec { hidden: hidden.clone(), ..spec.clone() };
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
        .map(|b| b.0.clone())
        .unwrap_or_default();
    Ok((best, sweep))
}

/// Runs the protocol on one dataset.
fn study(
    plugins: &Discovery,
    args: &ExperimentArgs,
    name: &str,
    file: &Path,
    objects: &[(String, String)],
) -> anyhow::Result<Study> {
    let splits: Vec<Arc<HashMap<String, Split>>> = (0..args.reps)
        .map(|seed| {
            stratified_split(objects, args.test_share, seed)
                .map(Arc::new)
                .with_context(|| format!("dataset '{name}'"))
        })
        .collect::<anyhow::Result<_>>()?;
    let sizes = splits.first().map_or((0, 0), |s| {
        let test = s.values().filter(|&&x| x == Split::Test).count();
        (s.len() - test, test)
    });
    let jobs: Vec<(FeatureSet, u64)> =
        args.features.iter().flat_map(|&f| (0..args.reps).map(move |r| (f, r))).collect();
    let started = std::time::Instant::now();
    let bar = crate::progress::counter(format!("{name}: fitting"), jobs.len(), "fits");
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<anyhow::Result<Repetition>> = jobs
        .par_iter()
        .map(|&(features, seed)| {
            let split = &splits[seed as usize];
            let candidates = if args.hidden.is_empty() {
                vec![features.default_hidden().to_string()]
            } else {
                args.hidden.clone()
            };
            let spec = args.training.spec(features, String::new(), seed);
            let context = || format!("{name}: {} repetition {seed}", features.name());
            let (hidden, sweep) =
                choose_hidden(plugins, file, objects, split, &candidates, &spec, args.test_share)
                    .with_context(context)?;
            let spec = FitSpec { hidden: hidden.clone(), ..spec };
            let fitted = fit_and_score(plugins, file, split.clone(), &spec).with_context(context);
            bar.inc(1);
            let done = finished.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            let fitted = fitted?;
            tracing::info!(
                "{name}: fitted {} seed {seed} ({done} of {}): accuracy {:.1} % in {:.2} s",
                features.name(),
                jobs.len(),
                100.0 * fitted.eval.accuracy,
                fitted.seconds
            );
            Ok(Repetition {
                features,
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
    bar.finish_and_clear();
    let mut repetitions: BTreeMap<FeatureSet, Vec<Repetition>> = BTreeMap::new();
    let mut classes = Vec::new();
    for r in results {
        let r = r?;
        if classes.is_empty() {
            classes = r.eval.classes.clone();
        }
        repetitions.entry(r.features).or_default().push(r);
    }
    for reps in repetitions.values_mut() {
        reps.sort_by_key(|r| r.seed);
    }
    Ok(Study {
        dataset: name.to_string(),
        features: args.features.clone(),
        reps: args.reps,
        sizes,
        classes,
        repetitions,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Friedman's test over the studies' mean accuracies (feature sets in `features` order).
pub fn rank_across(studies: &[Study], features: &[FeatureSet]) -> Option<Friedman> {
    let scores: Vec<Vec<f64>> = studies
        .iter()
        .map(|s| features.iter().map(|&f| mean_sd(&s.metric(f, |r| r.eval.accuracy)).0).collect())
        .collect();
    friedman(&scores)
}

/// Runs `dfr experiment`.
pub async fn run(ctx: &Context, mut args: ExperimentArgs) -> anyhow::Result<()> {
    if args.reps == 0 {
        bail!("--reps must be at least 1");
    }
    let mut seen = Vec::new();
    args.features.retain(|f| {
        let new = !seen.contains(f);
        seen.push(*f);
        new
    });
    if let Some(dir) = &args.report {
        dfr_store::check_output_folder(dir, &ctx.workspace)?;
        report::check_target(dir)?;
    }
    let Some(ws) = ctx.existing_workspace().await? else {
        bail!(
            "no dataset named '{}': workspace {} has no catalog",
            args.datasets[0],
            ctx.workspace.display()
        );
    };
    let mut inputs = Vec::new();
    for name in &args.datasets {
        let file = ws.dataset_file(name).await;
        let objects = ws.objects(name).await;
        inputs.push((name.clone(), file, objects));
    }
    ws.close().await;
    let mut checked = Vec::new();
    for (name, file, objects) in inputs {
        checked.push((name, file?, objects?));
    }
    let plugins = ctx.discover_plugins();
    let mut studies = Vec::new();
    for (name, file, objects) in &checked {
        let study = study(&plugins, &args, name, file, objects)?;
        if !args.json {
            print_study(&study);
        }
        studies.push(study);
    }
    let ranking = (studies.len() > 1).then(|| rank_across(&studies, &args.features)).flatten();
    if !args.json
        && let Some(f) = &ranking
    {
        print_ranking(f, &args.features, studies.len());
    }
    let document = study_json(&studies, &args.features, ranking.as_ref());
    if let Some(dir) = &args.report {
        report::write(dir, &studies, &args.features, ranking.as_ref(), &document)?;
        if !args.json {
            println!("wrote the report to {}", dir.display());
        }
    }
    if args.json {
        return output::json(&document);
    }
    Ok(())
}

/// The JSON printed by `--json`: one study's object, or `{"studies": […], "friedman": …}`.
pub fn study_json(studies: &[Study], features: &[FeatureSet], ranking: Option<&Friedman>) -> Value {
    if let [one] = studies {
        return one.to_json();
    }
    json!({
        "studies": studies.iter().map(Study::to_json).collect::<Vec<_>>(),
        "feature_sets": features.iter().map(|f| f.name()).collect::<Vec<_>>(),
        "friedman": ranking,
    })
}

/// `mean ± sd` in percent.
pub fn pct(xs: &[f64]) -> String {
    let (m, s) = mean_sd(xs);
    format!("{:.1} ± {:.1}", 100.0 * m, 100.0 * s)
}

/// The Table I analogue's rows: features, inputs, hidden, b = 0.1, b = 0.2, accuracy, MSE.
pub fn table_rows(study: &Study) -> Vec<Vec<String>> {
    study
        .features
        .iter()
        .map(|&set| {
            let (mse, mse_sd) = mean_sd(&study.metric(set, |r| r.eval.mse));
            let size = |i: usize| {
                mean_sd(&study.metric(set, |r| r.layers.get(i).copied().unwrap_or(0) as f64)).0
            };
            vec![
                set.name().to_string(),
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

/// Prints a study: the Table I analogue, per-class accuracy and the t-tests against the first
/// feature set (Weka's Experimenter's layout: v better, * worse at p < 0.05).
pub fn print_study(study: &Study) {
    println!(
        "{}: {} repetitions of a stratified {:.0} % / {:.0} % split ({} train, {} test objects; \
         mean ± sd on the test part), {:.1} s",
        study.dataset,
        study.reps,
        100.0 * study.sizes.0 as f64 / (study.sizes.0 + study.sizes.1).max(1) as f64,
        100.0 * study.sizes.1 as f64 / (study.sizes.0 + study.sizes.1).max(1) as f64,
        study.sizes.0,
        study.sizes.1,
        study.seconds
    );
    let mut table = output::table(TABLE_HEADER);
    for row in table_rows(study) {
        table.add_row(row);
    }
    println!("{table}");
    let mut header = vec!["class".to_string()];
    header.extend(study.features.iter().map(|f| f.name().to_string()));
    let mut classes = output::table(header);
    let per_set: Vec<Vec<(f64, f64)>> =
        study.features.iter().map(|&f| study.class_accuracy(f)).collect();
    for (k, class) in study.classes.iter().enumerate() {
        let mut row = vec![class.clone()];
        row.extend(per_set.iter().map(|s| {
            s.get(k)
                .map_or(String::new(), |(m, sd)| format!("{:.0} ± {:.0}", 100.0 * m, 100.0 * sd))
        }));
        classes.add_row(row);
    }
    println!("accuracy per class (%)\n{classes}");
    if let Some(&base) = study.features.first() {
        let mut tests = output::table(["versus", "accuracy difference (pp)", "t", "p", ""]);
        for (a, b, t) in study.t_tests().iter().filter(|(a, _, _)| *a == base) {
            let mark = if t.p < 0.05 {
                if t.mean_difference < 0.0 { "v better" } else { "* worse" }
            } else {
                ""
            };
            tests.add_row(vec![
                format!("{} − {}", b.name(), a.name()),
                format!("{:+.1}", -100.0 * t.mean_difference),
                format!("{:.2}", -t.t),
                format!("{:.3}", t.p),
                mark.to_string(),
            ]);
        }
        println!(
            "corrected resampled t-test against {} (Nadeau & Bengio; p < 0.05 marked)\n{tests}",
            base.name()
        );
    }
}

fn print_ranking(f: &Friedman, features: &[FeatureSet], datasets: usize) {
    let mut table = output::table(["features", "average rank"]);
    for (set, rank) in features.iter().zip(&f.average_ranks) {
        table.add_row(vec![set.name().to_string(), format!("{rank:.2}")]);
    }
    println!("ranks by mean accuracy across {datasets} datasets (1 is best)\n{table}");
    println!(
        "Friedman χ² = {:.3} (p = {:.4}), Iman–Davenport F = {:.3} (p = {:.4}); Nemenyi critical \
         difference at α = 0.05: {}",
        f.chi_square,
        f.p_chi_square,
        f.f,
        f.p_f,
        f.critical_difference
            .map_or("n/a (more than 10 feature sets)".into(), |cd| format!("{cd:.3}"))
    );
}
