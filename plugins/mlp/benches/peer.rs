//! The dfr side of `bench/peers.py`'s MLP items: a plain program (no criterion) that trains the
//! network on the feature matrices `peers.py` wrote and prints one JSON object, so that
//! scikit-learn's `MLPClassifier` and dfr's MLP train on the very same numbers in one run.
//!
//! ```text
//! peer --prefix P --inputs K --classes C --hidden H [--epochs E] [--reps R]
//!      [--learning-rate 0.3] [--momentum 0.2] [--batch 1]
//! ```
//!
//! `P_xtr.f64`, `P_ytr.f64`, `P_xte.f64`, `P_yte.f64` hold the training and test inputs (rows
//! of K little-endian f64) and class indices (one f64 each). Prints the seconds of each fit,
//! per epoch, and the test accuracy (argmax) of the last fit. Build and find it with
//! `cargo bench -p dfr-plugin-mlp --bench peer --no-run`.

use std::time::Instant;

use dfr_plugin_mlp::{Mlp, MlpParams};
use ndarray::{Array2, Axis};

type Result<T> = std::result::Result<T, String>;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn parsed<T: std::str::FromStr>(args: &[String], name: &str, default: Option<T>) -> Result<T> {
    match arg(args, name) {
        Some(v) => v.parse().map_err(|_| format!("{name}: '{v}' is not a valid value")),
        None => default.ok_or_else(|| format!("{name} is required")),
    }
}

fn read_f64(path: &str) -> Result<Vec<f64>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    if !bytes.len().is_multiple_of(8) {
        return Err(format!("{path}: {} bytes is not a whole number of f64", bytes.len()));
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect())
}

fn matrix(path: &str, cols: usize) -> Result<Array2<f64>> {
    let values = read_f64(path)?;
    if cols == 0 || !values.len().is_multiple_of(cols) {
        return Err(format!("{path}: {} values are not rows of {cols}", values.len()));
    }
    Array2::from_shape_vec((values.len() / cols, cols), values).map_err(|e| e.to_string())
}

fn labels(path: &str, classes: usize) -> Result<Vec<usize>> {
    read_f64(path)?
        .into_iter()
        .map(|y| {
            if y >= 0.0 && y.fract() == 0.0 && (y as usize) < classes {
                Ok(y as usize)
            } else {
                Err(format!("{path}: label {y} is not a class index below {classes}"))
            }
        })
        .collect()
}

fn run(args: &[String]) -> Result<String> {
    let prefix: String = parsed(args, "--prefix", None)?;
    let inputs: usize = parsed(args, "--inputs", None)?;
    let classes: usize = parsed(args, "--classes", None)?;
    let hidden: String = parsed(args, "--hidden", None)?;
    let epochs: usize = parsed(args, "--epochs", Some(500))?;
    let reps: usize = parsed(args, "--reps", Some(3))?;
    let lr: f64 = parsed(args, "--learning-rate", Some(0.3))?;
    let momentum: f64 = parsed(args, "--momentum", Some(0.2))?;
    let batch: usize = parsed(args, "--batch", Some(1))?;
    let xtr = matrix(&format!("{prefix}_xtr.f64"), inputs)?;
    let ytr = labels(&format!("{prefix}_ytr.f64"), classes)?;
    let xte = matrix(&format!("{prefix}_xte.f64"), inputs)?;
    let yte = labels(&format!("{prefix}_yte.f64"), classes)?;
    let params = MlpParams::new()
        .hidden(&hidden)
        .learning_rate(lr)
        .momentum(momentum)
        .batch_size(batch)
        .epochs(epochs)
        .seed(0)
        .check()
        .map_err(|e| e.to_string())?;
    let mut seconds = Vec::new();
    let mut accuracy = f64::NAN;
    let mut sizes = Vec::new();
    for _ in 0..reps {
        let started = Instant::now();
        let (net, _) = Mlp::fit(&params, xtr.view(), &ytr, classes).map_err(|e| e.to_string())?;
        seconds.push(started.elapsed().as_secs_f64());
        let scores = net.predict(xte.view()).map_err(|e| e.to_string())?;
        let correct = scores
            .axis_iter(Axis(0))
            .zip(&yte)
            .filter(|(row, y)| {
                let best = row
                    .iter()
                    .enumerate()
                    .fold((0, f64::NEG_INFINITY), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
                best.0 == **y
            })
            .count();
        accuracy = correct as f64 / yte.len().max(1) as f64;
        sizes = net.layer_sizes();
    }
    let list: Vec<String> = seconds.iter().map(|s| format!("{s:.6}")).collect();
    Ok(format!(
        "{{\"seconds\": [{}], \"epochs\": {epochs}, \"train\": {}, \"test\": {}, \
         \"layers\": {sizes:?}, \"accuracy\": {accuracy:.6}}}",
        list.join(", "),
        ytr.len(),
        yte.len()
    ))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    if args.is_empty() {
        // `cargo bench` without arguments runs every bench target: nothing to do here.
        return;
    }
    match run(&args) {
        Ok(json) => println!("{json}"),
        Err(e) => {
            eprintln!("peer: {e}");
            std::process::exit(1);
        }
    }
}
