//! One training epoch of the MLP (online SGD with momentum, batch size 1, the paper's setting)
//! on 210 objects — the training part of the simulated MIRA robot's 280 recordings — with the
//! paper's architectures: 120-60-14 (the normalised readings, 12 sensors × 10 points) and
//! 240-166-14 (dFr trends after selection); and, for scale, the same 240-166-14 network with
//! batches of 210 (the GEMM path) and with Adam; and a study-sized 714-500-14 network on 483
//! objects on one thread and on two.
//!
//! Inputs are uniform in [0, 1] from a seeded ChaCha8 stream, labels cycle through the 14
//! classes. Each iteration is `Mlp::fit` with `epochs = 1` (the initialisation is ~0.1 % of it).
//! Run: `cargo bench -p dfr-plugin-mlp --bench epoch`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dfr_plugin_mlp::{Mlp, MlpParams, Optimizer};
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn data(objects: usize, inputs: usize, classes: usize) -> (Array2<f64>, Vec<usize>) {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let x = Array2::from_shape_simple_fn((objects, inputs), || rng.random::<f64>());
    (x, (0..objects).map(|i| i % classes).collect())
}

fn epoch(c: &mut Criterion) {
    let mut group = c.benchmark_group("epoch");
    let (objects, classes) = (210, 14);
    for (inputs, hidden, batch, optimizer) in [
        (120, "60", 1, Optimizer::Sgd),
        (240, "166", 1, Optimizer::Sgd),
        (240, "166", 210, Optimizer::Sgd),
        (240, "166", 1, Optimizer::Adam),
    ] {
        let (x, t) = data(objects, inputs, classes);
        let params = MlpParams::new()
            .hidden(hidden)
            .optimizer(optimizer)
            .learning_rate(if optimizer == Optimizer::Adam { 0.001 } else { 0.3 })
            .momentum(0.2)
            .batch_size(batch)
            .epochs(1)
            .seed(0)
            .check()
            .expect("valid parameters");
        let name = format!("{inputs}-{hidden}-{classes}/{optimizer}/batch{batch}");
        group.bench_function(name, |b| {
            b.iter(|| black_box(Mlp::fit(&params, x.view(), &t, classes).expect("fits")))
        });
    }
    // The dfr+raw set of a 644-object study (594 dFr + 120 raw inputs, 0.7 × 714 hidden units),
    // 483 training objects, online SGD: one thread against two (Mlp::fit_with_threads; the
    // networks are the same bits).
    let (objects, inputs) = (483, 714);
    let (x, t) = data(objects, inputs, classes);
    let params =
        MlpParams::new().hidden("500").epochs(1).seed(0).check().expect("valid parameters");
    for threads in [1, 2] {
        let name = format!("{inputs}-500-{classes}/sgd/batch1/{objects}objects/threads{threads}");
        group.bench_function(name, |b| {
            b.iter(|| {
                black_box(
                    Mlp::fit_with_threads(&params, x.view(), &t, classes, &|| threads)
                        .expect("fits"),
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, epoch);
criterion_main!(benches);
