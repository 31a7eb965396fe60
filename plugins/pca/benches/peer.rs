//! The dfr side of `bench/peers.py`'s PCA items: a plain program (no criterion) that fits PCA
//! (variance share 0.95, the baseline's default) on the feature matrix `peers.py` wrote and
//! prints one JSON object, so that scikit-learn's `PCA` and dfr's fit the very same numbers.
//!
//! ```text
//! peer --prefix P --inputs K [--reps R]
//! ```
//!
//! `P_xtr.f64` holds the training rows (K little-endian f64 each). Prints the seconds of each
//! fit, the components kept and their explained-variance ratios' sum. Build and find it with
//! `cargo bench -p dfr-plugin-pca --bench peer --no-run`.

use std::time::Instant;

use dfr_plugin_pca::{Pca, PcaParams};
use faer::Mat;

type Result<T> = std::result::Result<T, String>;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned()
}

fn run(args: &[String]) -> Result<String> {
    let prefix = arg(args, "--prefix").ok_or("--prefix is required")?;
    let inputs: usize = arg(args, "--inputs")
        .ok_or("--inputs is required")?
        .parse()
        .map_err(|_| "--inputs must be a whole number")?;
    let reps: usize = match arg(args, "--reps") {
        Some(r) => r.parse().map_err(|_| "--reps must be a whole number")?,
        None => 50,
    };
    let path = format!("{prefix}_xtr.f64");
    let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
    let values: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect();
    if inputs == 0 || !bytes.len().is_multiple_of(8) || !values.len().is_multiple_of(inputs) {
        return Err(format!("{path}: {} bytes are not rows of {inputs} f64", bytes.len()));
    }
    let rows = values.len() / inputs;
    let x = Mat::from_fn(rows, inputs, |i, j| values[i * inputs + j]);
    let params = PcaParams::new().variance(0.95).check().map_err(|e| e.to_string())?;
    let mut seconds = Vec::new();
    let mut kept = (0, 0.0);
    for _ in 0..reps {
        let started = Instant::now();
        let pca = Pca::fit(&params, x.as_ref()).map_err(|e| e.to_string())?;
        seconds.push(started.elapsed().as_secs_f64());
        kept = (pca.n_components(), pca.explained_variance_ratio().iter().sum::<f64>());
    }
    let list: Vec<String> = seconds.iter().map(|s| format!("{s:.7}")).collect();
    Ok(format!(
        "{{\"seconds\": [{}], \"rows\": {rows}, \"components\": {}, \"ratio_sum\": {:.12}}}",
        list.join(", "),
        kept.0,
        kept.1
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
