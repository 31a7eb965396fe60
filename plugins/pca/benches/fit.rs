//! The PCA fit (variance share 0.95, the baseline's default) on feature matrices of the sizes
//! the study meets: 210 × 120 (MIRA's normalised readings, training part), 210 × 594 (its dFr
//! trends: more features than objects, the SVD route), 60 × 60 (BasicMotions' readings), and a
//! larger 20 000 × 200 for scale.
//!
//! Columns are correlated Gaussians (each mixes the previous one) from a seeded ChaCha8 stream.
//! Run: `cargo bench -p dfr-plugin-pca --bench fit`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dfr_plugin_pca::algorithm::Pca;
use dfr_plugin_pca::hyperparams::PcaParams;
use faer::Mat;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn features(n: usize, p: usize) -> Mat<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut x = Mat::zeros(n, p);
    for i in 0..n {
        let mut prev = 0.0;
        for j in 0..p {
            let g: f64 = StandardNormal.sample(&mut rng);
            prev = 0.7 * prev + g;
            x[(i, j)] = prev;
        }
    }
    x
}

fn fit(c: &mut Criterion) {
    let params = PcaParams::new().variance(0.95).check().expect("valid parameters");
    let mut group = c.benchmark_group("pca_fit");
    for (n, p) in [(210, 120), (210, 594), (60, 60), (20_000, 200)] {
        let x = features(n, p);
        group.bench_function(format!("{n}x{p}"), |b| {
            b.iter(|| black_box(Pca::fit(&params, x.as_ref()).expect("fits")))
        });
    }
    group.finish();
}

criterion_group!(benches, fit);
criterion_main!(benches);
