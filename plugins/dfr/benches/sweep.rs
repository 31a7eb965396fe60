//! The miner's single sweep: time per dFr value and the ratios it holds, for one object of
//! T = 10 … 10 000 time points and 12 sensors. The time per value stays flat and the retained
//! ratios stay at 2 × pairs whatever T: memory does not grow with T.
//!
//! Run: `cargo bench -p dfr-plugin-dfr --bench sweep`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dfr_plugin_dfr::miner::{PairSweep, Pairs};

fn sweep(c: &mut Criterion) {
    let sensors = 12;
    let mut group = c.benchmark_group("single_sweep");
    for t in [10usize, 100, 1_000, 10_000] {
        let readings: Vec<Vec<f64>> = (0..t)
            .map(|i| (0..sensors).map(|s| ((i * 7 + s * 13) % 101) as f64 / 100.0).collect())
            .collect();
        let pairs = Pairs::all(sensors);
        let values = (pairs.len() * (t - 1)) as u64;
        group.throughput(Throughput::Elements(values));
        let mut retained = 0;
        group.bench_with_input(BenchmarkId::from_parameter(t), &readings, |b, readings| {
            b.iter(|| {
                let mut sweep = PairSweep::new(pairs.clone(), sensors, 0.01);
                let mut sum = 0.0;
                for row in readings {
                    if let Some(v) = sweep.push(row) {
                        sum += v[0];
                    }
                }
                retained = sweep.retained_ratios();
                black_box(sum)
            });
        });
        println!("T = {t}: retained ratios {retained} (2 × {} pairs)", pairs.len());
    }
    group.finish();
}

criterion_group!(benches, sweep);
criterion_main!(benches);
