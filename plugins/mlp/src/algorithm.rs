//! The network itself, on ndarray matrices (no Arrow): a feed-forward MLP trained by
//! back-propagation of the squared error.
//!
//! - Layers: inputs → ≥ 1 hidden layer (sigmoid, tanh or relu) → one sigmoid output per class.
//! - Targets are one-hot. The loss of one object is E = ½ Σ_k (y_k − t_k)², the constant ½ of
//!   the back-propagation literature (Rumelhart et al. 1986, Weka), so the output delta is
//!   (y − t) ⊙ y(1 − y) without a factor 2. A mini-batch's gradient is the *mean* of its objects'
//!   gradients, so batch size 1 is exactly Weka's online update and larger batches keep the
//!   same scale of learning rate.
//! - Weights start uniform in [−0.05, 0.05] (Weka), biases too, drawn from a
//!   [`ChaCha8Rng`] seeded with the seed: layer by layer, the weight matrix row by row (inputs ×
//!   units) then the biases. Every epoch visits the training objects in an order shuffled by the
//!   same generator. Nothing runs on other threads, so a seed gives the same network bit for bit
//!   (on one machine and build: matrixmultiply picks its kernel, FMA or not, by CPU).
//!
//! Where the time goes: per mini-batch of m objects and each layer of k inputs and n units,
//! three matrix products of m·k·n multiply-adds each — forward `A·W`, backward `Δ·Wᵀ` (not for
//! the first layer: inputs need no delta) and the gradient `Aᵀ·Δ` — through matrixmultiply's
//! `general_mat_mul` into buffers allocated once per fit ([`Workspace`]); then one element-wise
//! pass over the activations (an `exp` per unit and object, the only transcendental work besides
//! Adam's) and one over the weights for the update. With SGD the gradient product writes
//! straight into the velocity (`V ← μ·V − (η/m)·AᵀΔ`), so the update is a single add. Nothing is
//! allocated inside the epoch loop.
//!
//! Batch size 1 (online updates, the default) has its own path: a one-row GEMM would pad the
//! row to the kernel's 4–8 and pack W on every call, so the forward pass is a sum of W's rows
//! (skipping zero inputs), the backward pass row dot products, and the outer product `aᵀδ` is
//! fused into the update — SGD touches W and V once per object, Adam W, M and V once. There the
//! update's memory traffic (SGD) or Adam's √ and division per weight dominate. Measured on a
//! paper-sized 240-166-14 network, 210 objects, release build, one core: ≈ 5 ms per epoch with
//! SGD online, ≈ 20 ms with Adam online, ≈ 1.2 ms with batches of 200 (GEMM-bound); a busy
//! machine adds up to half again.

use std::sync::atomic::{AtomicUsize, Ordering};

use ndarray::linalg::general_mat_mul;
use ndarray::{Array1, Array2, ArrayView2, Axis, Zip, s};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::errors::MlpError;
use crate::hyperparams::{
    Activation, MAX_WEIGHT_MAGNITUDE, MlpValidParams, Optimizer, check_network_size, sigmoid,
};

/// Initial weights and biases are uniform in [−INIT_RANGE, INIT_RANGE] (Weka).
pub const INIT_RANGE: f64 = 0.05;
/// Adam's β₁.
pub const ADAM_BETA1: f64 = 0.9;
/// Adam's β₂.
pub const ADAM_BETA2: f64 = 0.999;
/// Adam's ε.
pub const ADAM_EPSILON: f64 = 1e-8;

/// One layer of connections: `weights` is inputs × units, so a batch's net inputs are
/// `A · weights + biases` (one row per object).
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Inputs × units.
    pub weights: Array2<f64>,
    /// One per unit.
    pub biases: Array1<f64>,
}

/// A trained (or restored) network.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    activation: Activation,
    layers: Vec<Layer>,
}

/// What training did.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingReport {
    /// The mean loss ½Σ(y − t)² per object in each epoch (measured on the forward passes of
    /// the epoch, while the weights moved).
    pub loss: Vec<f64>,
    /// With early stopping: the validation accuracy after each epoch (empty without).
    pub validation: Vec<f64>,
    /// With early stopping: the epoch (1-based) of the best validation accuracy, whose network
    /// [`Mlp::fit`] returns.
    pub best_epoch: Option<usize>,
    /// Weight updates made.
    pub updates: u64,
}

impl TrainingReport {
    /// The last epoch's mean loss.
    pub fn final_loss(&self) -> f64 {
        self.loss.last().copied().unwrap_or(f64::NAN)
    }
}

impl Mlp {
    /// A network from its layers; their shapes must chain (each layer's units are the next
    /// one's inputs) and there must be at least one hidden layer.
    pub fn from_layers(activation: Activation, layers: Vec<Layer>) -> Result<Self, MlpError> {
        if layers.len() < 2 {
            return Err(MlpError::Shape(format!(
                "an MLP has at least one hidden layer, so at least 2 layers of weights; got {}",
                layers.len()
            )));
        }
        for (i, l) in layers.iter().enumerate() {
            if l.weights.ncols() != l.biases.len() {
                return Err(MlpError::Shape(format!(
                    "layer {i} has {} units but {} biases",
                    l.weights.ncols(),
                    l.biases.len()
                )));
            }
            if l.weights.nrows() == 0 || l.weights.ncols() == 0 {
                return Err(MlpError::Shape(format!("layer {i} is empty")));
            }
            if i > 0 && layers[i - 1].weights.ncols() != l.weights.nrows() {
                return Err(MlpError::Shape(format!(
                    "layer {} has {} units but layer {i} takes {} inputs",
                    i - 1,
                    layers[i - 1].weights.ncols(),
                    l.weights.nrows()
                )));
            }
        }
        Ok(Mlp { activation, layers })
    }

    /// Randomly initialised weights for these layer sizes (inputs, hidden…, outputs).
    fn initialise(activation: Activation, sizes: &[usize], rng: &mut ChaCha8Rng) -> Self {
        let layers = sizes
            .windows(2)
            .map(|w| {
                let weights = Array2::from_shape_simple_fn((w[0], w[1]), || {
                    rng.random_range(-INIT_RANGE..=INIT_RANGE)
                });
                let biases = Array1::from_shape_simple_fn(w[1], || {
                    rng.random_range(-INIT_RANGE..=INIT_RANGE)
                });
                Layer { weights, biases }
            })
            .collect();
        Mlp { activation, layers }
    }

    /// Trains a network on `x` (objects × inputs) with `targets[i]` the class index of object
    /// `i`, for `classes` classes.
    pub fn fit(
        params: &MlpValidParams,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        classes: usize,
    ) -> Result<(Mlp, TrainingReport), MlpError> {
        let _running = RunningFit::start();
        Mlp::fit_with_threads(params, x, targets, classes, &threads_now)
    }

    /// [`fit`](Self::fit) with the threads of each epoch given by `threads` (the result does not
    /// depend on them: see [`parallel_block`]). When more than one is offered, the fit runs on a
    /// thread of the plugin's pool, so that handing half a pass to another costs a steal, not a
    /// wake-up from outside the pool.
    pub fn fit_with_threads(
        params: &MlpValidParams,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        classes: usize,
        threads: &(dyn Fn() -> usize + Sync),
    ) -> Result<(Mlp, TrainingReport), MlpError> {
        if threads() > 1 && rayon::current_thread_index().is_none() {
            return rayon::scope(|_| Mlp::train(params, x, targets, classes, threads));
        }
        Mlp::train(params, x, targets, classes, threads)
    }

    /// [`fit_with_threads`](Self::fit_with_threads) on the calling thread.
    fn train(
        params: &MlpValidParams,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        classes: usize,
        threads: &(dyn Fn() -> usize + Sync),
    ) -> Result<(Mlp, TrainingReport), MlpError> {
        let (n, inputs) = x.dim();
        if targets.len() != n {
            return Err(MlpError::Shape(format!("{n} objects but {} targets", targets.len())));
        }
        if n == 0 {
            return Err(MlpError::NoTrainRows);
        }
        if inputs == 0 {
            return Err(MlpError::NoFeatures);
        }
        if classes < 2 {
            return Err(MlpError::Shape(format!("{classes} classes; the MLP needs at least 2")));
        }
        if let Some(&t) = targets.iter().find(|&&t| t >= classes) {
            return Err(MlpError::Shape(format!("target {t} is not below {classes} classes")));
        }
        let mut sizes = vec![inputs];
        sizes.extend(params.hidden().resolve(inputs, classes));
        sizes.push(classes);
        check_network_size(&sizes)?;

        let mut rng = ChaCha8Rng::seed_from_u64(params.seed());
        let mut net = Mlp::initialise(params.activation(), &sizes, &mut rng);
        // With early stopping, a stratified share of the objects is held out of training and
        // scored after every epoch; the rest are trained on.
        let (mut order, validation) = if params.early_stopping() {
            let (train, held) =
                validation_split(targets, classes, params.validation_fraction(), params.seed())?;
            let x_val = x.select(Axis(0), &held);
            let t_val: Vec<usize> = held.iter().map(|&i| targets[i]).collect();
            (train, Some((x_val, t_val)))
        } else {
            ((0..n).collect::<Vec<usize>>(), None)
        };
        let trained = order.len();
        let batch = params.batch_size().min(trained);
        let mut ws = Workspace::new(&sizes, batch, params.optimizer());
        // The losses grow with the epochs actually run (early stopping or divergence may end
        // training long before `epochs`).
        let mut report = TrainingReport {
            loss: Vec::new(),
            validation: Vec::new(),
            best_epoch: None,
            updates: 0,
        };
        let mut rule = match &validation {
            Some(_) => Stopping::on_score(params.tol(), params.n_iter_no_change()),
            None if params.tol() > 0.0 => {
                Stopping::on_loss(params.tol(), params.n_iter_no_change())
            }
            None => Stopping::never(),
        };
        let mut best_layers: Option<Vec<Layer>> = None;
        for _ in 0..params.epochs() {
            ws.threads = threads();
            order.shuffle(&mut rng);
            let mut total = 0.0;
            for chunk in order.chunks(batch) {
                total += net.step(params, &mut ws, x, targets, chunk);
                report.updates += 1;
            }
            let loss = total / trained as f64;
            report.loss.push(loss);
            net.check_converging(params, report.loss.len(), loss)?;
            let observed = match &validation {
                Some((x_val, t_val)) => {
                    let score = net.accuracy(x_val.view(), t_val)?;
                    report.validation.push(score);
                    score
                }
                None => loss,
            };
            let verdict = rule.observe(observed);
            if verdict.best && validation.is_some() {
                report.best_epoch = Some(report.loss.len());
                best_layers = Some(net.layers.clone());
            }
            if verdict.stop {
                break;
            }
        }
        if let Some(layers) = best_layers {
            net.layers = layers;
        }
        Ok((net, report))
    }

    /// The share of `targets` that the network's argmax output gets right on `x`.
    pub fn accuracy(&self, x: ArrayView2<'_, f64>, targets: &[usize]) -> Result<f64, MlpError> {
        let scores = self.predict(x)?;
        let right = scores
            .axis_iter(Axis(0))
            .zip(targets)
            .filter(|(row, t)| crate::metrics::argmax(*row) == **t)
            .count();
        Ok(right as f64 / targets.len().max(1) as f64)
    }

    /// The largest |weight| or |bias| (NaN if any is NaN).
    pub fn max_abs_weight(&self) -> f64 {
        self.layers.iter().flat_map(|l| l.weights.iter().chain(&l.biases)).fold(
            0.0,
            |m: f64, &w| if w.is_nan() || m.is_nan() { f64::NAN } else { m.max(w.abs()) },
        )
    }

    /// After each epoch: training has diverged, and stops with an error naming the learning
    /// rate, once the epoch's loss is not finite or a weight is NaN or beyond
    /// [`MAX_WEIGHT_MAGNITUDE`] (see there why finite but huge weights count too). One pass over
    /// the weights per epoch, against the epoch's n passes.
    fn check_converging(
        &self,
        params: &MlpValidParams,
        epoch: usize,
        loss: f64,
    ) -> Result<(), MlpError> {
        let largest = self.max_abs_weight();
        let what = if !loss.is_finite() {
            format!("the loss became {loss}")
        } else if largest.is_nan() || largest > MAX_WEIGHT_MAGNITUDE {
            format!("a weight reached {largest:e}, beyond ±{MAX_WEIGHT_MAGNITUDE:e}")
        } else {
            return Ok(());
        };
        Err(MlpError::InvalidParameter {
            name: "learning_rate",
            reason: format!(
                "training diverged at epoch {epoch} of {} ({what}) with learning rate {:?}; \
                 lower it",
                params.epochs(),
                params.learning_rate()
            ),
        })
    }

    /// One forward and backward pass over the objects `rows` of `x`, and the weight update;
    /// returns the summed loss of those objects.
    fn step(
        &mut self,
        params: &MlpValidParams,
        ws: &mut Workspace,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        rows: &[usize],
    ) -> f64 {
        if let [row] = rows
            && self.standard_layout()
        {
            return self.step_online(params, ws, x, targets, *row);
        }
        self.step_batch(params, ws, x, targets, rows)
    }

    /// [`step`](Self::step) on ndarray views, for any batch (the online path's reference).
    fn step_batch(
        &mut self,
        params: &MlpValidParams,
        ws: &mut Workspace,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        rows: &[usize],
    ) -> f64 {
        let m = rows.len();
        let depth = self.layers.len();
        // Gather the batch's inputs and one-hot targets.
        {
            let mut input = ws.acts[0].slice_mut(s![..m, ..]);
            let mut target = ws.target.slice_mut(s![..m, ..]);
            target.fill(0.0);
            for (r, &i) in rows.iter().enumerate() {
                input.row_mut(r).assign(&x.row(i));
                target[[r, targets[i]]] = 1.0;
            }
        }
        // Forward: acts[l + 1] = f(acts[l] · W_l + b_l).
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(l + 1);
            let a_in = before[l].slice(s![..m, ..]);
            let mut z = after[0].slice_mut(s![..m, ..]);
            z.assign(&layer.biases);
            if m == 1 {
                // z ← b + Σ_i a_i·W[i, :]: one contiguous pass over W (a GEMM with one row
                // pads it to the kernel's 4–8 rows and packs W first), skipping zero inputs.
                let mut z = z.row_mut(0);
                for (&a, w) in a_in.row(0).iter().zip(layer.weights.rows()) {
                    if a != 0.0 {
                        z.scaled_add(a, &w);
                    }
                }
            } else {
                gemm(ws.threads, 1.0, a_in, layer.weights.view(), 1.0, z.view_mut());
            }
            let f = if l + 1 == depth { Activation::Sigmoid } else { self.activation };
            match f {
                Activation::Sigmoid => z.mapv_inplace(sigmoid),
                f => z.mapv_inplace(|v| f.apply(v)),
            }
        }
        // Output delta and loss: δ = (y − t) ⊙ y(1 − y).
        let mut loss = 0.0;
        Zip::from(ws.deltas[depth - 1].slice_mut(s![..m, ..]))
            .and(ws.acts[depth].slice(s![..m, ..]))
            .and(ws.target.slice(s![..m, ..]))
            .for_each(|d, &y, &t| {
                let e = y - t;
                loss += e * e;
                *d = e * y * (1.0 - y);
            });
        // Backward, with the weights before this update: δ_l = (δ_{l+1} · W_{l+1}ᵀ) ⊙ f′.
        for l in (0..depth - 1).rev() {
            let (before, after) = ws.deltas.split_at_mut(l + 1);
            let d_next = after[0].slice(s![..m, ..]);
            let mut d = before[l].slice_mut(s![..m, ..]);
            let w_next = &self.layers[l + 1].weights;
            if m == 1 {
                let d_next = d_next.row(0);
                for (d, w) in d.row_mut(0).iter_mut().zip(w_next.rows()) {
                    *d = w.dot(&d_next);
                }
            } else {
                gemm(ws.threads, 1.0, d_next, w_next.t(), 0.0, d.view_mut());
            }
            let f = self.activation;
            Zip::from(&mut d)
                .and(ws.acts[l + 1].slice(s![..m, ..]))
                .for_each(|d, &a| *d *= f.derivative_from_output(a));
        }
        // Update.
        let scale = 1.0 / m as f64;
        match &mut ws.optimizer {
            OptimizerState::Sgd { vw, vb } => {
                let (lr, mu) = (params.learning_rate(), params.momentum());
                for (l, layer) in self.layers.iter_mut().enumerate() {
                    let a = ws.acts[l].slice(s![..m, ..]);
                    let d = ws.deltas[l].slice(s![..m, ..]);
                    // V ← μ·V − (η/m)·Aᵀ·Δ, then W ← W + V.
                    if m == 1 {
                        // The outer product, the velocity and the weights in one pass.
                        let d = d.row(0);
                        let rows = vw[l].rows_mut().into_iter().zip(layer.weights.rows_mut());
                        for ((mut v, mut w), &a) in rows.zip(a.row(0)) {
                            let g = -lr * a;
                            Zip::from(&mut v).and(&mut w).and(&d).for_each(|v, w, &d| {
                                *v = mu * *v + g * d;
                                *w += *v;
                            });
                        }
                    } else {
                        gemm(ws.threads, -lr * scale, a.t(), d, mu, vw[l].view_mut());
                        layer.weights += &vw[l];
                    }
                    vb[l] *= mu;
                    for row in d.axis_iter(Axis(0)) {
                        vb[l].scaled_add(-lr * scale, &row);
                    }
                    layer.biases += &vb[l];
                }
            }
            OptimizerState::Adam { gw, gb, mw, vw, mb, vb, t } => {
                *t += 1;
                let t = *t as i32;
                let step = params.learning_rate() * (1.0 - ADAM_BETA2.powi(t)).sqrt()
                    / (1.0 - ADAM_BETA1.powi(t));
                for (l, layer) in self.layers.iter_mut().enumerate() {
                    let a = ws.acts[l].slice(s![..m, ..]);
                    let d = ws.deltas[l].slice(s![..m, ..]);
                    if m == 1 {
                        // The outer product fused into the update: one pass over W, M, V.
                        let d = d.row(0);
                        let rows = layer.weights.rows_mut().into_iter().zip(mw[l].rows_mut());
                        for (((mut w, mut m1), mut m2), &a) in
                            rows.zip(vw[l].rows_mut()).zip(a.row(0))
                        {
                            Zip::from(&mut w)
                                .and(&mut m1)
                                .and(&mut m2)
                                .and(&d)
                                .for_each(|w, m1, m2, &d| adam_step(w, m1, m2, a * d, step));
                        }
                    } else {
                        gemm(ws.threads, scale, a.t(), d, 0.0, gw[l].view_mut());
                        adam_update(&mut layer.weights, &gw[l], &mut mw[l], &mut vw[l], step);
                    }
                    gb[l].fill(0.0);
                    for row in d.axis_iter(Axis(0)) {
                        gb[l].scaled_add(scale, &row);
                    }
                    adam_update(&mut layer.biases, &gb[l], &mut mb[l], &mut vb[l], step);
                }
            }
        }
        0.5 * loss
    }

    /// Whether every weight matrix is in row-major order, which the online path reads as
    /// slices (a network from [`Mlp::from_layers`] may be in any order; the others always are).
    fn standard_layout(&self) -> bool {
        self.layers.iter().all(|l| l.weights.is_standard_layout())
    }

    /// [`step`](Self::step) for one object (batch size 1), on the CPU's widest vectors: the same
    /// operations in the same order as the general path, so the same bits (see
    /// [`online_step`]).
    fn step_online(
        &mut self,
        params: &MlpValidParams,
        ws: &mut Workspace,
        x: ArrayView2<'_, f64>,
        targets: &[usize],
        row: usize,
    ) -> f64 {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the feature the function is compiled for.
                return unsafe { online_step_avx512(self, params, ws, x, targets, row) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: as above.
                return unsafe { online_step_avx2(self, params, ws, x, targets, row) };
            }
        }
        online_step(self, params, ws, x, targets, row)
    }

    /// The outputs (objects × classes, each in [0, 1]) for `x` (objects × inputs).
    pub fn predict(&self, x: ArrayView2<'_, f64>) -> Result<Array2<f64>, MlpError> {
        if x.ncols() != self.inputs() {
            return Err(MlpError::Shape(format!(
                "{} inputs given to a network of {}",
                x.ncols(),
                self.inputs()
            )));
        }
        let depth = self.layers.len();
        let mut a = x.to_owned();
        for (l, layer) in self.layers.iter().enumerate() {
            let mut z = Array2::zeros((a.nrows(), layer.weights.ncols()));
            z.assign(&layer.biases);
            general_mat_mul(1.0, &a, &layer.weights, 1.0, &mut z);
            let f = if l + 1 == depth { Activation::Sigmoid } else { self.activation };
            z.mapv_inplace(|v| f.apply(v));
            a = z;
        }
        Ok(a)
    }

    /// The hidden units' activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// The layers of weights, input side first.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// Units per layer: inputs, hidden…, outputs.
    pub fn layer_sizes(&self) -> Vec<usize> {
        let mut sizes = vec![self.inputs()];
        sizes.extend(self.layers.iter().map(|l| l.weights.ncols()));
        sizes
    }

    /// The number of inputs.
    pub fn inputs(&self) -> usize {
        self.layers[0].weights.nrows()
    }

    /// The number of outputs (classes).
    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.weights.ncols())
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn online_step_avx512(
    net: &mut Mlp,
    params: &MlpValidParams,
    ws: &mut Workspace,
    x: ArrayView2<'_, f64>,
    targets: &[usize],
    row: usize,
) -> f64 {
    online_step(net, params, ws, x, targets, row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn online_step_avx2(
    net: &mut Mlp,
    params: &MlpValidParams,
    ws: &mut Workspace,
    x: ArrayView2<'_, f64>,
    targets: &[usize],
    row: usize,
) -> f64 {
    online_step(net, params, ws, x, targets, row)
}

/// `z ← z + a·w`, element by element (ndarray's `scaled_add`).
#[inline(always)]
fn axpy(z: &mut [f64], a: f64, w: &[f64]) {
    for (z, &w) in z.iter_mut().zip(w) {
        *z += a * w;
    }
}

/// `Σ x_i·y_i` with ndarray's 1-D `dot` (`numeric_util::unrolled_dot`): eight partial sums
/// over blocks of eight, combined as (p0 + p4) + (p1 + p5) + …, then the remainder in order —
/// so that this gives the bits the general path gets from ndarray.
#[inline(always)]
fn dot8(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (mut xs, mut ys) = (&x[..n], &y[..n]);
    let mut p = [0.0f64; 8];
    while let (Some((xb, xr)), Some((yb, yr))) =
        (xs.split_first_chunk::<8>(), ys.split_first_chunk::<8>())
    {
        for j in 0..8 {
            p[j] += xb[j] * yb[j];
        }
        (xs, ys) = (xr, yr);
    }
    let mut sum = 0.0;
    sum += p[0] + p[4];
    sum += p[1] + p[5];
    sum += p[2] + p[6];
    sum += p[3] + p[7];
    for (&x, &y) in xs.iter().zip(ys) {
        sum += x * y;
    }
    sum
}

/// One online step (batch size 1): forward, backward and update of every layer, the hot loops
/// on slices so that they inline into the per-instruction-set copies above.
///
/// Per layer of k inputs and n units: the forward pass adds `a_i · W[i, :]` for each nonzero
/// input (one pass over W), the backward pass takes `δ_i = W[i, :] · δ_next` (one more), and the
/// update fuses the outer product `aᵀδ` with the velocity (SGD: `V ← μV − η·a_i·δ`, `W ← W + V`)
/// or with Adam's moments — one pass over W and its state.
#[inline(always)]
fn online_step(
    net: &mut Mlp,
    params: &MlpValidParams,
    ws: &mut Workspace,
    x: ArrayView2<'_, f64>,
    targets: &[usize],
    row: usize,
) -> f64 {
    let depth = net.layers.len();
    let activation = net.activation;
    for (dst, &v) in ws.acts[0].iter_mut().zip(x.row(row)) {
        *dst = v;
    }
    // Forward: acts[l + 1] = f(b_l + Σ_i a_i·W_l[i, :]), skipping zero inputs.
    for (l, layer) in net.layers.iter().enumerate() {
        let (before, after) = ws.acts.split_at_mut(l + 1);
        let units = layer.biases.len();
        let (Some(a_in), Some(z), Some(w), Some(b)) = (
            before[l].as_slice(),
            after[0].as_slice_mut(),
            layer.weights.as_slice(),
            layer.biases.as_slice(),
        ) else {
            unreachable_layout();
            return f64::NAN;
        };
        let z = &mut z[..units];
        z.copy_from_slice(b);
        let block = parallel_block(ws.threads, w.len(), units);
        if block < units {
            z.par_chunks_mut(block)
                .enumerate()
                .for_each(|(c, z)| forward_columns_dispatched(z, a_in, w, units, c * block));
        } else {
            forward_columns(z, a_in, w, units, 0);
        }
        let f = if l + 1 == depth { Activation::Sigmoid } else { activation };
        match f {
            Activation::Sigmoid => z.iter_mut().for_each(|v| *v = sigmoid(*v)),
            f => z.iter_mut().for_each(|v| *v = f.apply(*v)),
        }
    }
    // Output delta and loss: δ = (y − t) ⊙ y(1 − y).
    let target = targets[row];
    let mut loss = 0.0;
    {
        let classes = net.layers[depth - 1].biases.len();
        let (Some(d), Some(y)) = (ws.deltas[depth - 1].as_slice_mut(), ws.acts[depth].as_slice())
        else {
            unreachable_layout();
            return f64::NAN;
        };
        for (k, (d, &y)) in d[..classes].iter_mut().zip(&y[..classes]).enumerate() {
            let e = y - if k == target { 1.0 } else { 0.0 };
            loss += e * e;
            *d = e * y * (1.0 - y);
        }
    }
    // Backward, with the weights before this update: δ_l = (W_{l+1} · δ_{l+1}) ⊙ f′.
    for l in (0..depth - 1).rev() {
        let (before, after) = ws.deltas.split_at_mut(l + 1);
        let next = &net.layers[l + 1];
        let (units, next_units) = (net.layers[l].biases.len(), next.biases.len());
        let (Some(d), Some(d_next), Some(w), Some(a)) = (
            before[l].as_slice_mut(),
            after[0].as_slice(),
            next.weights.as_slice(),
            ws.acts[l + 1].as_slice(),
        ) else {
            unreachable_layout();
            return f64::NAN;
        };
        let (d, d_next, a) = (&mut d[..units], &d_next[..next_units], &a[..units]);
        let block = parallel_block(ws.threads, w.len(), units);
        if block < units {
            d.par_chunks_mut(block)
                .zip(w.par_chunks(block * next_units))
                .zip(a.par_chunks(block))
                .for_each(|((d, w), a)| backward_rows_dispatched(d, w, d_next, a, activation));
        } else {
            backward_rows(d, w, d_next, a, activation);
        }
    }
    // Update.
    let lr = params.learning_rate();
    match &mut ws.optimizer {
        OptimizerState::Sgd { vw, vb } => {
            let mu = params.momentum();
            for (l, layer) in net.layers.iter_mut().enumerate() {
                let units = layer.biases.len();
                let (Some(a), Some(d), Some(v), Some(w)) = (
                    ws.acts[l].as_slice(),
                    ws.deltas[l].as_slice(),
                    vw[l].as_slice_mut(),
                    layer.weights.as_slice_mut(),
                ) else {
                    unreachable_layout();
                    return f64::NAN;
                };
                let d = &d[..units];
                let inputs = w.len() / units;
                let block = parallel_block(ws.threads, w.len(), inputs);
                if block < inputs {
                    v.par_chunks_mut(block * units)
                        .zip(w.par_chunks_mut(block * units))
                        .zip(a[..inputs].par_chunks(block))
                        .for_each(|((v, w), a)| sgd_rows_dispatched(v, w, a, d, lr, mu));
                } else {
                    sgd_rows(v, w, a, d, lr, mu);
                }
                vb[l] *= mu;
                vb[l].scaled_add(-lr, &ws.deltas[l].row(0));
                layer.biases += &vb[l];
            }
        }
        OptimizerState::Adam { gb, mw, vw, mb, vb, t, .. } => {
            *t += 1;
            let t = *t as i32;
            let step = lr * (1.0 - ADAM_BETA2.powi(t)).sqrt() / (1.0 - ADAM_BETA1.powi(t));
            for (l, layer) in net.layers.iter_mut().enumerate() {
                let units = layer.biases.len();
                let (Some(a), Some(d), Some(m1), Some(m2), Some(w)) = (
                    ws.acts[l].as_slice(),
                    ws.deltas[l].as_slice(),
                    mw[l].as_slice_mut(),
                    vw[l].as_slice_mut(),
                    layer.weights.as_slice_mut(),
                ) else {
                    unreachable_layout();
                    return f64::NAN;
                };
                let d = &d[..units];
                let inputs = w.len() / units;
                let block = parallel_block(ws.threads, w.len(), inputs);
                if block < inputs {
                    w.par_chunks_mut(block * units)
                        .zip(m1.par_chunks_mut(block * units))
                        .zip(m2.par_chunks_mut(block * units))
                        .zip(a[..inputs].par_chunks(block))
                        .for_each(|(((w, m1), m2), a)| adam_rows_dispatched(w, m1, m2, a, d, step));
                } else {
                    adam_rows(w, m1, m2, a, d, step);
                }
                gb[l].fill(0.0);
                gb[l].scaled_add(1.0, &ws.deltas[l].row(0));
                adam_update(&mut layer.biases, &gb[l], &mut mb[l], &mut vb[l], step);
            }
        }
    }
    0.5 * loss
}

/// Layers with fewer weights than this take their online pass on one thread: handing half of
/// a pass to another thread costs a few microseconds of synchronisation, worth it only when the
/// pass over the weights takes tens (a 594 × 416 layer: ≈ 60 µs a pass).
pub const PARALLEL_MIN_WEIGHTS: usize = 65_536;

/// The block of rows (or columns) each thread takes of a pass over a layer of `weights` weights
/// split along a dimension of `len`: `len` itself (one block, no parallelism) for one thread or
/// a small layer. Every element is computed by the same operations in the same order whatever
/// the blocks, so the threads change the time, never the bits.
fn parallel_block(threads: usize, weights: usize, len: usize) -> usize {
    if threads <= 1 || weights < PARALLEL_MIN_WEIGHTS || len < 2 {
        return len.max(1);
    }
    len.div_ceil(threads.min(len))
}

/// `z[j] += Σ_i a_i · w[i, col0 + j]` over the nonzero inputs `a_in`, for the columns of `z`
/// (`w` row-major with `units` columns): the forward pass of one object through one layer.
#[inline(always)]
fn forward_columns(z: &mut [f64], a_in: &[f64], w: &[f64], units: usize, col0: usize) {
    let len = z.len();
    for (&a, row) in a_in.iter().zip(w.chunks_exact(units)) {
        if a != 0.0 {
            axpy(z, a, &row[col0..col0 + len]);
        }
    }
}

/// `d_i = (w[i, :] · d_next) · f′(a_i)` for the rows of `w` (`d_next.len()` columns): the
/// backward pass of one object through one layer.
#[inline(always)]
fn backward_rows(d: &mut [f64], w: &[f64], d_next: &[f64], a: &[f64], f: Activation) {
    for ((d, w), &a) in d.iter_mut().zip(w.chunks_exact(d_next.len())).zip(a) {
        *d = dot8(w, d_next) * f.derivative_from_output(a);
    }
}

/// SGD with momentum on the rows of one layer for one object: `V ← μV − η·a_i·δ`, `W ← W + V`
/// (`d.len()` columns; `a` the rows' inputs).
#[inline(always)]
fn sgd_rows(v: &mut [f64], w: &mut [f64], a: &[f64], d: &[f64], lr: f64, mu: f64) {
    let units = d.len();
    for ((v, w), &a) in v.chunks_exact_mut(units).zip(w.chunks_exact_mut(units)).zip(a) {
        let g = -lr * a;
        for ((v, w), &d) in v.iter_mut().zip(w.iter_mut()).zip(d) {
            *v = mu * *v + g * d;
            *w += *v;
        }
    }
}

/// Adam on the rows of one layer for one object, the gradient `a_i·δ` fused in.
#[inline(always)]
fn adam_rows(w: &mut [f64], m1: &mut [f64], m2: &mut [f64], a: &[f64], d: &[f64], step: f64) {
    let units = d.len();
    let rows = w.chunks_exact_mut(units).zip(m1.chunks_exact_mut(units));
    for (((w, m1), m2), &a) in rows.zip(m2.chunks_exact_mut(units)).zip(a) {
        for (((w, m1), m2), &d) in w.iter_mut().zip(m1).zip(m2).zip(d) {
            adam_step(w, m1, m2, a * d, step);
        }
    }
}

/// `$name` calls `$kernel` compiled for the CPU's widest vectors (AVX-512, AVX2, else the
/// baseline): the parallel blocks run on other threads, outside the online step's own
/// per-instruction-set copy. The copies compute the same bits (no fused multiply-adds).
macro_rules! dispatched {
    ($name:ident = $kernel:ident($($arg:ident: $ty:ty),*)) => {
        #[doc = concat!("[`", stringify!($kernel), "`] on the CPU's widest vectors.")]
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) {
                    $kernel($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) {
                    $kernel($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the feature the function is compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $kernel($($arg),*)
        }
    };
}

dispatched!(forward_columns_dispatched = forward_columns(z: &mut [f64], a_in: &[f64], w: &[f64], units: usize, col0: usize));
dispatched!(backward_rows_dispatched = backward_rows(d: &mut [f64], w: &[f64], d_next: &[f64], a: &[f64], f: Activation));
dispatched!(sgd_rows_dispatched = sgd_rows(v: &mut [f64], w: &mut [f64], a: &[f64], d: &[f64], lr: f64, mu: f64));
dispatched!(adam_rows_dispatched = adam_rows(w: &mut [f64], m1: &mut [f64], m2: &mut [f64], a: &[f64], d: &[f64], step: f64));

/// `c ← α·a·b + β·c`, the rows of `c` (and `a`) split among `threads` (at multiples of 64 rows,
/// so that every element falls in the same kind of matrixmultiply tile as in one product, and
/// gets the same bits) when the product is large enough to repay a thread.
fn gemm(
    threads: usize,
    alpha: f64,
    a: ArrayView2<'_, f64>,
    b: ArrayView2<'_, f64>,
    beta: f64,
    mut c: ndarray::ArrayViewMut2<'_, f64>,
) {
    const ALIGN: usize = 64;
    let rows = c.nrows();
    let work = rows * b.nrows() * b.ncols();
    if threads <= 1 || rows < 2 * ALIGN || work < 64 * PARALLEL_MIN_WEIGHTS {
        general_mat_mul(alpha, &a, &b, beta, &mut c);
        return;
    }
    let half = threads / 2;
    let mid = (rows * half / threads).div_ceil(ALIGN) * ALIGN;
    let (a1, a2) = a.split_at(Axis(0), mid);
    let (c1, c2) = c.split_at(Axis(0), mid);
    rayon::join(
        || gemm(half, alpha, a1, b, beta, c1),
        || gemm(threads - half, alpha, a2, b, beta, c2),
    );
}

/// Fits running in this process now, for [`threads_now`].
static RUNNING_FITS: AtomicUsize = AtomicUsize::new(0);

/// One fit counted in [`RUNNING_FITS`] while it lives.
struct RunningFit;

impl RunningFit {
    fn start() -> Self {
        RUNNING_FITS.fetch_add(1, Ordering::SeqCst);
        RunningFit
    }
}

impl Drop for RunningFit {
    fn drop(&mut self) {
        RUNNING_FITS.fetch_sub(1, Ordering::SeqCst);
    }
}

/// The threads one fit may use for its next epoch: the plugin's thread pool (one thread per core,
/// or `RAYON_NUM_THREADS`) shared among the fits running in the process at that moment. A study
/// running at least as many fits as cores gets one thread a fit (no synchronisation at all); a
/// lone `dfr train`, a study of fewer fits than cores, and a study's last fits get the rest.
pub fn threads_now() -> usize {
    (rayon::current_num_threads() / RUNNING_FITS.load(Ordering::SeqCst).max(1)).max(1)
}

/// The online path's buffers and weights are all row-major (the workspace makes them so and
/// [`Mlp::step`] checks the weights first), so a non-slice view is a bug, caught in debug
/// builds; release builds return a NaN loss, which `fit` reports as divergence.
#[inline(always)]
fn unreachable_layout() {
    debug_assert!(false, "the online path needs row-major matrices");
}

/// One Adam step on `w` with gradient `g` and moments `m`, `v`.
fn adam_update<D: ndarray::Dimension>(
    w: &mut ndarray::Array<f64, D>,
    g: &ndarray::Array<f64, D>,
    m: &mut ndarray::Array<f64, D>,
    v: &mut ndarray::Array<f64, D>,
    step: f64,
) {
    Zip::from(w).and(g).and(m).and(v).for_each(|w, &g, m, v| adam_step(w, m, v, g, step));
}

/// One Adam step on one weight.
#[inline(always)]
fn adam_step(w: &mut f64, m: &mut f64, v: &mut f64, g: f64, step: f64) {
    *m = ADAM_BETA1 * *m + (1.0 - ADAM_BETA1) * g;
    *v = ADAM_BETA2 * *v + (1.0 - ADAM_BETA2) * g * g;
    *w -= step * *m / (v.sqrt() + ADAM_EPSILON);
}

/// When training stops: scikit-learn's two rules, each counting the epochs in a row that did not
/// improve on the best so far by more than `tol`, and stopping once there are `patience` of them.
#[derive(Debug, Clone, PartialEq)]
pub struct Stopping {
    /// Some(higher is better) for a rule in force, None to train every epoch.
    higher_is_better: Option<bool>,
    tol: f64,
    patience: usize,
    best: f64,
    stale: usize,
}

/// What [`Stopping::observe`] concluded from one epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    /// The epoch is the best so far (strictly better than every earlier one).
    pub best: bool,
    /// Training stops after this epoch.
    pub stop: bool,
}

impl Stopping {
    /// Every epoch runs (tol 0 without early stopping: Weka's and the paper's protocol).
    pub fn never() -> Self {
        Stopping { higher_is_better: None, tol: 0.0, patience: 0, best: f64::NAN, stale: 0 }
    }

    /// The training loss: an epoch is stale unless its loss is below the best by more than
    /// `tol` (scikit-learn with `early_stopping=False`).
    pub fn on_loss(tol: f64, patience: usize) -> Self {
        Stopping { higher_is_better: Some(false), tol, patience, best: f64::INFINITY, stale: 0 }
    }

    /// The validation accuracy: an epoch is stale unless its accuracy beats the best by more
    /// than `tol` (scikit-learn with `early_stopping=True`, whose stale test is
    /// `score < best + tol`, the same for any tol below one validation object's share
    /// when tol > 0).
    pub fn on_score(tol: f64, patience: usize) -> Self {
        Stopping { higher_is_better: Some(true), tol, patience, best: f64::NEG_INFINITY, stale: 0 }
    }

    /// Takes one epoch's loss or score.
    pub fn observe(&mut self, value: f64) -> Verdict {
        let Some(higher) = self.higher_is_better else {
            return Verdict { best: false, stop: false };
        };
        let (improved, best) = if higher {
            (value > self.best + self.tol, value > self.best)
        } else {
            (value < self.best - self.tol, value < self.best)
        };
        self.stale = if improved { 0 } else { self.stale + 1 };
        if best {
            self.best = value;
        }
        Verdict { best, stop: self.stale >= self.patience }
    }
}

/// Early stopping's validation share: of each class's objects (shuffled by a ChaCha8 stream of
/// the seed, stream 1, apart from the weights' stream 0), round(share × count) are held out,
/// at most all but one. Returns (the objects trained on, those held out), each in index order;
/// an error when nothing would be held out.
pub fn validation_split(
    targets: &[usize],
    classes: usize,
    share: f64,
    seed: u64,
) -> Result<(Vec<usize>, Vec<usize>), MlpError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    let mut held = Vec::new();
    for class in 0..classes {
        let mut members: Vec<usize> = (0..targets.len()).filter(|&i| targets[i] == class).collect();
        members.shuffle(&mut rng);
        let k =
            ((members.len() as f64 * share).round() as usize).min(members.len().saturating_sub(1));
        held.extend_from_slice(&members[..k]);
    }
    if held.is_empty() {
        return Err(MlpError::InvalidParameter {
            name: "validation_fraction",
            reason: format!(
                "{share} of {} training objects holds out none for early stopping's validation; \
                 raise it or turn early_stopping off",
                targets.len()
            ),
        });
    }
    held.sort_unstable();
    let mut is_held = vec![false; targets.len()];
    for &i in &held {
        is_held[i] = true;
    }
    let train = (0..targets.len()).filter(|&i| !is_held[i]).collect();
    Ok((train, held))
}

/// Buffers for one fit, sized for the largest batch: nothing is allocated per batch.
#[derive(Debug)]
struct Workspace {
    /// acts[0] is the batch's inputs, acts[l + 1] the outputs of layer l (batch × units).
    acts: Vec<Array2<f64>>,
    /// deltas[l]: ∂E/∂(net input) of layer l's units (batch × units).
    deltas: Vec<Array2<f64>>,
    /// One-hot targets (batch × classes).
    target: Array2<f64>,
    optimizer: OptimizerState,
    /// The threads a step may use (see [`threads_now`]; 1 in the tests' plain workspaces).
    threads: usize,
}

/// The optimiser's memory, one entry per layer.
#[derive(Debug)]
enum OptimizerState {
    Sgd {
        vw: Vec<Array2<f64>>,
        vb: Vec<Array1<f64>>,
    },
    Adam {
        gw: Vec<Array2<f64>>,
        gb: Vec<Array1<f64>>,
        mw: Vec<Array2<f64>>,
        vw: Vec<Array2<f64>>,
        mb: Vec<Array1<f64>>,
        vb: Vec<Array1<f64>>,
        t: u64,
    },
}

impl Workspace {
    fn new(sizes: &[usize], batch: usize, optimizer: Optimizer) -> Self {
        let mats = || sizes.windows(2).map(|w| Array2::zeros((w[0], w[1]))).collect::<Vec<_>>();
        let vecs = || sizes[1..].iter().map(|&n| Array1::zeros(n)).collect::<Vec<_>>();
        let optimizer = match optimizer {
            Optimizer::Sgd => OptimizerState::Sgd { vw: mats(), vb: vecs() },
            Optimizer::Adam => OptimizerState::Adam {
                gw: mats(),
                gb: vecs(),
                mw: mats(),
                vw: mats(),
                mb: vecs(),
                vb: vecs(),
                t: 0,
            },
        };
        Workspace {
            acts: sizes.iter().map(|&n| Array2::zeros((batch, n))).collect(),
            deltas: sizes[1..].iter().map(|&n| Array2::zeros((batch, n))).collect(),
            target: Array2::zeros((batch, sizes[sizes.len() - 1])),
            optimizer,
            threads: 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use ndarray::array;

    use super::*;
    use crate::hyperparams::{MAX_EPOCHS, MlpParams};
    use crate::metrics;

    fn xor() -> (Array2<f64>, Vec<usize>) {
        (array![[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]], vec![0, 1, 1, 0])
    }

    /// Three linearly separable blobs in 2-D.
    fn blobs() -> (Array2<f64>, Vec<usize>) {
        let centres = [(0.15, 0.15), (0.85, 0.2), (0.5, 0.85)];
        let offsets = [(0.0, 0.0), (0.05, 0.03), (-0.04, 0.05), (0.03, -0.05), (-0.05, -0.02)];
        let mut x = Vec::new();
        let mut t = Vec::new();
        for (c, &(cx, cy)) in centres.iter().enumerate() {
            for &(dx, dy) in &offsets {
                x.extend([cx + dx, cy + dy]);
                t.push(c);
            }
        }
        (Array2::from_shape_vec((t.len(), 2), x).expect("shape"), t)
    }

    fn accuracy(net: &Mlp, x: &Array2<f64>, t: &[usize], classes: usize) -> f64 {
        let names: Vec<String> = (0..classes).map(|c| c.to_string()).collect();
        let labels: Vec<String> = t.iter().map(|c| c.to_string()).collect();
        let scores = net.predict(x.view()).expect("predicts");
        metrics::accuracy(&labels, &names, scores.view()).expect("accuracy")
    }

    #[test]
    fn a_diverging_fit_stops_at_once_with_an_error_naming_the_learning_rate() {
        // η = 1e308 saturates every unit within an epoch: the weights stay finite (≈ 1e304) and
        // the loss too, so only the magnitude rule catches it, in the first epoch.
        let (x, t) = blobs();
        for optimizer in [Optimizer::Sgd, Optimizer::Adam] {
            let params = MlpParams::new()
                .hidden("4")
                .optimizer(optimizer)
                .learning_rate(1e308)
                .epochs(MAX_EPOCHS)
                .check()
                .expect("valid");
            let started = std::time::Instant::now();
            let e = Mlp::fit(&params, x.view(), &t, 3).expect_err("diverges").to_string();
            assert!(e.contains("learning_rate") && e.contains("1e308"), "{e}");
            assert!(e.contains("diverged at epoch 1 of 1000000"), "{e}");
            assert!(started.elapsed().as_secs() < 5, "stopped at once");
        }
        // Too many weights: refused before any is allocated.
        let params = MlpParams::new().hidden("50000000,50000000").check().expect("valid");
        let e = Mlp::fit(&params, x.view(), &t, 3).expect_err("too big").to_string();
        assert!(e.contains("hidden") && e.contains("limit"), "{e}");
    }

    #[test]
    fn learns_xor_with_sgd_and_momentum() {
        // 2-8-2, online updates; with these parameters every one of 200 seeds tried reaches
        // 100 % (and outputs on the right side of 0.4/0.6) within 400 epochs.
        let (x, t) = xor();
        for seed in [0, 1] {
            let params = MlpParams::new()
                .hidden("8")
                .learning_rate(0.3)
                .momentum(0.9)
                .epochs(600)
                .seed(seed)
                .check()
                .expect("valid");
            let (net, report) = Mlp::fit(&params, x.view(), &t, 2).expect("fits");
            assert_eq!(net.layer_sizes(), vec![2, 8, 2]);
            assert_eq!(accuracy(&net, &x, &t, 2), 1.0, "loss {}", report.final_loss());
            assert!(report.final_loss() < report.loss[0]);
        }
    }

    #[test]
    fn learns_xor_with_adam() {
        // As above: every one of 200 seeds tried reaches 100 % within 300 epochs.
        let (x, t) = xor();
        let params = MlpParams::new()
            .hidden("8")
            .optimizer(Optimizer::Adam)
            .learning_rate(0.025)
            .epochs(400)
            .seed(1)
            .check()
            .expect("valid");
        let (net, report) = Mlp::fit(&params, x.view(), &t, 2).expect("fits");
        assert_eq!(accuracy(&net, &x, &t, 2), 1.0, "loss {}", report.final_loss());
    }

    #[test]
    fn early_stopping_ends_training_once_the_loss_stalls() {
        let (x, t) = blobs();
        let base = MlpParams::new().learning_rate(0.5).epochs(2000).seed(3);
        let (full_net, full) =
            Mlp::fit(&base.clone().check().expect("valid"), x.view(), &t, 3).expect("fits");
        assert_eq!(full.loss.len(), 2000, "tol 0 trains every epoch");
        let params = base.tol(1e-4).n_iter_no_change(10).check().expect("valid");
        let (net, report) = Mlp::fit(&params, x.view(), &t, 3).expect("fits");
        let epochs = report.loss.len();
        assert!(epochs < 2000, "stopped early");
        // The rule: each of the last 10 epochs failed to beat the best loss before it by
        // more than tol.
        for i in epochs - 10..epochs {
            let best = report.loss[..i].iter().cloned().fold(f64::INFINITY, f64::min);
            assert!(report.loss[i] > best - 1e-4, "epoch {i} improved");
        }
        assert_eq!(accuracy(&net, &x, &t, 3), accuracy(&full_net, &x, &t, 3));
        // The same seed takes the same path: the stopped run is a prefix of the full one.
        assert_eq!(report.loss[..], full.loss[..epochs]);
    }

    #[test]
    fn learns_three_separable_classes_with_sgd_and_adam() {
        let (x, t) = blobs();
        for (optimizer, lr, epochs, batch) in [
            (Optimizer::Sgd, 0.5, 150, 1),
            (Optimizer::Adam, 0.02, 150, 1),
            (Optimizer::Sgd, 1.0, 600, 5),
        ] {
            let params = MlpParams::new()
                .optimizer(optimizer)
                .learning_rate(lr)
                .momentum(0.5)
                .epochs(epochs)
                .batch_size(batch)
                .seed(3)
                .check()
                .expect("valid");
            let (net, report) = Mlp::fit(&params, x.view(), &t, 3).expect("fits");
            assert_eq!(
                accuracy(&net, &x, &t, 3),
                1.0,
                "{optimizer} batch {batch}: loss {}",
                report.final_loss()
            );
        }
    }

    #[test]
    fn tanh_and_relu_hidden_units_train() {
        let (x, t) = blobs();
        for activation in [Activation::Tanh, Activation::Relu] {
            let params = MlpParams::new()
                .hidden("6")
                .activation(activation)
                .learning_rate(0.5)
                .epochs(100)
                .seed(5)
                .check()
                .expect("valid");
            let (net, _) = Mlp::fit(&params, x.view(), &t, 3).expect("fits");
            assert_eq!(accuracy(&net, &x, &t, 3), 1.0, "{activation}");
        }
    }

    #[test]
    fn a_seed_fixes_the_network() {
        let (x, t) = blobs();
        let fit = |seed: u64, optimizer: Optimizer| {
            let params = MlpParams::new()
                .hidden("5,4")
                .optimizer(optimizer)
                .epochs(20)
                .batch_size(4)
                .seed(seed)
                .check()
                .expect("valid");
            Mlp::fit(&params, x.view(), &t, 3).expect("fits")
        };
        for optimizer in [Optimizer::Sgd, Optimizer::Adam] {
            assert_eq!(fit(7, optimizer), fit(7, optimizer));
            assert_ne!(fit(7, optimizer).0, fit(8, optimizer).0);
        }
    }

    /// One SGD step without momentum moves every weight by −η times the gradient of the mean
    /// loss ½Σ(y − t)², which finite differences of `predict` confirm — for the online path
    /// (one object) and the GEMM path (a batch of three).
    #[test]
    fn back_propagation_matches_finite_differences() {
        let x = array![[0.2, 0.9, 0.4], [0.7, 0.1, 0.0], [0.5, 0.5, 1.0]];
        let t = [1, 0, 1];
        let lr = 0.1;
        for activation in [Activation::Sigmoid, Activation::Tanh, Activation::Relu] {
            for n in [1, 3] {
                let x = x.slice(s![..n, ..]);
                let params = MlpParams::new()
                    .hidden("4")
                    .activation(activation)
                    .learning_rate(lr)
                    .momentum(0.0)
                    .epochs(1)
                    .batch_size(n)
                    .seed(11)
                    .check()
                    .expect("valid");
                let mut rng = ChaCha8Rng::seed_from_u64(11);
                let before = Mlp::initialise(activation, &[3, 4, 2], &mut rng);
                let (after, _) = Mlp::fit(&params, x, &t[..n], 2).expect("fits");
                let loss = |net: &Mlp| {
                    let y = net.predict(x).expect("predicts");
                    let mut e = 0.0;
                    for (i, row) in y.rows().into_iter().enumerate() {
                        for (j, &y) in row.iter().enumerate() {
                            let target = if t[i] == j { 1.0 } else { 0.0 };
                            e += 0.5 * (y - target) * (y - target);
                        }
                    }
                    e / n as f64
                };
                let h = 1e-6;
                for l in 0..2 {
                    let (rows, cols) = before.layers[l].weights.dim();
                    for (i, j) in (0..rows).flat_map(|i| (0..cols).map(move |j| (i, j))) {
                        let mut plus = before.clone();
                        plus.layers[l].weights[[i, j]] += h;
                        let mut minus = before.clone();
                        minus.layers[l].weights[[i, j]] -= h;
                        let numeric = (loss(&plus) - loss(&minus)) / (2.0 * h);
                        let step =
                            after.layers[l].weights[[i, j]] - before.layers[l].weights[[i, j]];
                        assert!(
                            (step + lr * numeric).abs() < 1e-8,
                            "{activation}, batch {n}, layer {l} weight ({i}, {j}): step {step}, \
                             −η·gradient {}",
                            -lr * numeric
                        );
                    }
                    for j in 0..cols {
                        let mut plus = before.clone();
                        plus.layers[l].biases[j] += h;
                        let mut minus = before.clone();
                        minus.layers[l].biases[j] -= h;
                        let numeric = (loss(&plus) - loss(&minus)) / (2.0 * h);
                        let step = after.layers[l].biases[j] - before.layers[l].biases[j];
                        assert!((step + lr * numeric).abs() < 1e-8, "{activation} bias {l}/{j}");
                    }
                }
            }
        }
    }

    #[test]
    fn initial_weights_are_in_wekas_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let net = Mlp::initialise(Activation::Sigmoid, &[30, 20, 3], &mut rng);
        let all: Vec<f64> =
            net.layers.iter().flat_map(|l| l.weights.iter().chain(&l.biases).copied()).collect();
        assert!(all.iter().all(|w| w.abs() <= INIT_RANGE));
        assert!(all.iter().any(|w| w.abs() > 0.9 * INIT_RANGE), "spread over the range");
    }

    #[test]
    fn bad_shapes_are_errors() {
        let (x, t) = xor();
        let params = MlpParams::new().epochs(1).check().expect("valid");
        assert!(Mlp::fit(&params, x.view(), &t[..3], 2).is_err());
        assert!(Mlp::fit(&params, x.view(), &t, 1).is_err());
        assert!(Mlp::fit(&params, x.view(), &[0, 1, 2, 0], 2).is_err());
        let (net, _) = Mlp::fit(&params, x.view(), &t, 2).expect("fits");
        assert!(net.predict(Array2::zeros((1, 3)).view()).is_err());
        assert!(Mlp::from_layers(Activation::Sigmoid, net.layers()[..1].to_vec()).is_err());
    }

    /// The online path gives the bits of the general (ndarray) path, for every activation and
    /// optimiser, on inputs with zeros (which the forward pass skips), and so does each
    /// instruction set's copy of it.
    #[test]
    fn the_online_path_is_bit_identical_to_the_general_one() {
        let sizes = [21, 13, 9, 4];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let x = Array2::from_shape_fn((12, 21), |(i, j)| {
            if (i + j) % 5 == 0 { 0.0 } else { rng.random::<f64>() }
        });
        let t: Vec<usize> = (0..12).map(|i| i % 4).collect();
        for optimizer in [Optimizer::Sgd, Optimizer::Adam] {
            for activation in [Activation::Sigmoid, Activation::Tanh, Activation::Relu] {
                let params = MlpParams::new()
                    .activation(activation)
                    .optimizer(optimizer)
                    .learning_rate(0.1)
                    .momentum(0.5)
                    .check()
                    .expect("valid");
                let start = Mlp::initialise(activation, &sizes, &mut ChaCha8Rng::seed_from_u64(1));
                let (mut general, mut online, mut plain) = (start.clone(), start.clone(), start);
                let mut wg = Workspace::new(&sizes, 1, optimizer);
                let mut wo = Workspace::new(&sizes, 1, optimizer);
                let mut wp = Workspace::new(&sizes, 1, optimizer);
                for epoch in 0..3 {
                    for r in 0..12 {
                        let lg = general.step_batch(&params, &mut wg, x.view(), &t, &[r]);
                        let lo = online.step(&params, &mut wo, x.view(), &t, &[r]);
                        let lp = online_step(&mut plain, &params, &mut wp, x.view(), &t, r);
                        assert_eq!(lg.to_bits(), lo.to_bits(), "{optimizer} {activation} {epoch}");
                        assert_eq!(lg.to_bits(), lp.to_bits(), "{optimizer} {activation} {epoch}");
                    }
                }
                assert_eq!(general, online, "{optimizer} {activation}");
                assert_eq!(general, plain, "{optimizer} {activation}");
            }
        }
    }

    /// The stopping rules on constructed sequences, worked by hand.
    #[test]
    fn stopping_triggers_at_the_epoch_the_rule_says() {
        let run = |mut rule: Stopping, values: &[f64]| {
            values.iter().position(|&v| rule.observe(v).stop).map(|i| i + 1)
        };
        // Validation accuracy, tol 0, patience 3: epochs 1 and 2 improve (0.5, 0.6); 3 (equal),
        // 4 (worse) and 5 (equal) do not: it stops after epoch 5, whatever follows.
        let scores = [0.5, 0.6, 0.6, 0.55, 0.6, 0.9, 0.9];
        assert_eq!(run(Stopping::on_score(0.0, 3), &scores), Some(5));
        // With tol 0.05, 0.62 after 0.6 is no improvement either.
        assert_eq!(run(Stopping::on_score(0.05, 2), &[0.5, 0.6, 0.62, 0.64, 0.7]), Some(4));
        // A rise resets the count: 0.7 at epoch 4 restarts it, so patience 3 ends at epoch 7.
        assert_eq!(run(Stopping::on_score(0.0, 3), &[0.5, 0.6, 0.6, 0.7, 0.7, 0.6, 0.7]), Some(7));
        // Training loss, tol 0.01, patience 2: 0.495 and 0.49 fall by less than 0.01 below the
        // best before them (0.5, then 0.495): it stops after epoch 4.
        assert_eq!(run(Stopping::on_loss(0.01, 2), &[1.0, 0.5, 0.495, 0.49, 0.3]), Some(4));
        assert_eq!(run(Stopping::never(), &[1.0, 1.0, 1.0, 1.0]), None);
        // The best epoch is the strictly best one so far.
        let mut rule = Stopping::on_score(0.0, 10);
        let best: Vec<bool> = [0.5, 0.5, 0.7, 0.6].iter().map(|&v| rule.observe(v).best).collect();
        assert_eq!(best, [true, false, true, false]);
    }

    #[test]
    fn the_validation_share_is_stratified_disjoint_and_fixed_by_the_seed() {
        // 20 objects of class 0, 10 of class 1, 1 of class 2: round(0.1 × n) held out of each,
        // and never a class's last object.
        let targets: Vec<usize> = (0..31)
            .map(|i| {
                if i < 20 {
                    0
                } else if i < 30 {
                    1
                } else {
                    2
                }
            })
            .collect();
        let (train, held) = validation_split(&targets, 3, 0.1, 4).expect("a split");
        let count = |ids: &[usize], c: usize| ids.iter().filter(|&&i| targets[i] == c).count();
        assert_eq!([count(&held, 0), count(&held, 1), count(&held, 2)], [2, 1, 0]);
        assert_eq!(train.len() + held.len(), 31);
        assert!(held.iter().all(|i| !train.contains(i)));
        assert_eq!(validation_split(&targets, 3, 0.1, 4).expect("again"), (train, held.clone()));
        assert_ne!(validation_split(&targets, 3, 0.1, 5).expect("another seed").1, held);
        let e = validation_split(&[0, 0, 1, 1], 2, 0.1, 0).expect_err("none held out").to_string();
        assert!(e.contains("validation_fraction") && e.contains("4 training objects"), "{e}");
    }

    /// With early stopping the fit trains on the other objects, scores the held-out ones after
    /// every epoch, stops `n_iter_no_change` epochs after the best one and returns that epoch's
    /// network: its accuracy on the held-out objects is the recorded best.
    #[test]
    fn early_stopping_keeps_the_best_epoch_on_the_validation_share() {
        let (x, t) = blobs();
        // Harder data: the blobs with every third object's class swapped, so that validation
        // accuracy stalls below 1.
        let t: Vec<usize> =
            t.iter().enumerate().map(|(i, &c)| if i % 3 == 0 { (c + 1) % 3 } else { c }).collect();
        let params = MlpParams::new()
            .learning_rate(0.5)
            .epochs(3000)
            .seed(2)
            .early_stopping(true)
            .validation_fraction(0.4)
            .n_iter_no_change(15)
            .check()
            .expect("valid");
        let (net, report) = Mlp::fit(&params, x.view(), &t, 3).expect("fits");
        let epochs = report.loss.len();
        assert!(epochs < 3000, "stopped early");
        assert_eq!(report.validation.len(), epochs);
        let best = report.best_epoch.expect("a best epoch");
        let first_max = report
            .validation
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |b, (i, &v)| if v > b.1 { (i + 1, v) } else { b });
        assert_eq!(best, first_max.0);
        assert_eq!(epochs, best + 15, "stops 15 epochs after the last improvement");
        let (_, held) = validation_split(&t, 3, 0.4, 2).expect("the same split");
        let t_val: Vec<usize> = held.iter().map(|&i| t[i]).collect();
        let kept = net.accuracy(x.select(Axis(0), &held).view(), &t_val).expect("scores");
        assert_eq!(kept, first_max.1);
        // Trained on the 9 other objects only: 15 objects, 2 of each class held out.
        assert_eq!(held.len(), 6);
        assert_eq!(report.updates, 9 * epochs as u64);
    }

    /// Two mini-batch SGD steps with momentum on a 2-2-2 sigmoid network, computed here with
    /// plain scalars (the formulas of back-propagation written out), against `fit` with
    /// batch size 2 on 4 objects (one epoch, two batches in the shuffled order).
    #[test]
    fn a_mini_batch_step_matches_back_propagation_by_hand() {
        let x = [[0.2, 0.9], [0.7, 0.1], [0.5, 0.5], [0.1, 0.3]];
        let t = [1usize, 0, 1, 0];
        let (lr, mu) = (0.4, 0.3);
        let params = MlpParams::new()
            .hidden("2")
            .learning_rate(lr)
            .momentum(mu)
            .epochs(1)
            .batch_size(2)
            .seed(9)
            .check()
            .expect("valid");
        // The same start and order as fit: initialise, then one shuffle.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let start = Mlp::initialise(Activation::Sigmoid, &[2, 2, 2], &mut rng);
        let mut order: Vec<usize> = (0..4).collect();
        order.shuffle(&mut rng);
        let xs = Array2::from_shape_vec((4, 2), x.concat()).expect("shape");
        let (after, report) = Mlp::fit(&params, xs.view(), &t, 2).expect("fits");
        assert_eq!(report.updates, 2);

        let sig = |z: f64| 1.0 / (1.0 + (-z).exp());
        // w1[i][j]: input i → hidden j; w2[j][k]: hidden j → output k.
        let mut w1 = [[0.0; 2]; 2];
        let mut w2 = [[0.0; 2]; 2];
        let mut b1 = [0.0; 2];
        let mut b2 = [0.0; 2];
        for i in 0..2 {
            for j in 0..2 {
                w1[i][j] = start.layers[0].weights[[i, j]];
                w2[i][j] = start.layers[1].weights[[i, j]];
            }
            b1[i] = start.layers[0].biases[i];
            b2[i] = start.layers[1].biases[i];
        }
        let (mut v1, mut v2, mut vb1, mut vb2) = ([[0.0; 2]; 2], [[0.0; 2]; 2], [0.0; 2], [0.0; 2]);
        for batch in order.chunks(2) {
            let (mut g1, mut g2, mut gb1, mut gb2) =
                ([[0.0; 2]; 2], [[0.0; 2]; 2], [0.0; 2], [0.0; 2]);
            for &o in batch {
                let h: Vec<f64> =
                    (0..2).map(|j| sig(b1[j] + x[o][0] * w1[0][j] + x[o][1] * w1[1][j])).collect();
                let y: Vec<f64> =
                    (0..2).map(|k| sig(b2[k] + h[0] * w2[0][k] + h[1] * w2[1][k])).collect();
                let d2: Vec<f64> = (0..2)
                    .map(|k| (y[k] - if t[o] == k { 1.0 } else { 0.0 }) * y[k] * (1.0 - y[k]))
                    .collect();
                let d1: Vec<f64> = (0..2)
                    .map(|j| (w2[j][0] * d2[0] + w2[j][1] * d2[1]) * h[j] * (1.0 - h[j]))
                    .collect();
                for a in 0..2 {
                    for b in 0..2 {
                        g1[a][b] += x[o][a] * d1[b] / 2.0;
                        g2[a][b] += h[a] * d2[b] / 2.0;
                    }
                    gb1[a] += d1[a] / 2.0;
                    gb2[a] += d2[a] / 2.0;
                }
            }
            for a in 0..2 {
                for b in 0..2 {
                    v1[a][b] = mu * v1[a][b] - lr * g1[a][b];
                    w1[a][b] += v1[a][b];
                    v2[a][b] = mu * v2[a][b] - lr * g2[a][b];
                    w2[a][b] += v2[a][b];
                }
                vb1[a] = mu * vb1[a] - lr * gb1[a];
                b1[a] += vb1[a];
                vb2[a] = mu * vb2[a] - lr * gb2[a];
                b2[a] += vb2[a];
            }
        }
        for a in 0..2 {
            for b in 0..2 {
                assert!((after.layers[0].weights[[a, b]] - w1[a][b]).abs() < 1e-14, "w1 {a}{b}");
                assert!((after.layers[1].weights[[a, b]] - w2[a][b]).abs() < 1e-14, "w2 {a}{b}");
            }
            assert!((after.layers[0].biases[a] - b1[a]).abs() < 1e-14, "b1 {a}");
            assert!((after.layers[1].biases[a] - b2[a]).abs() < 1e-14, "b2 {a}");
        }
        // And the steps moved the weights (the comparison is not between two starts).
        assert!((after.layers[1].weights[[0, 0]] - start.layers[1].weights[[0, 0]]).abs() > 1e-6);
    }

    /// A fit gives the same network bit for bit on 1, 2 or 3 threads — online and in batches
    /// (the parallel blocks and the split matrix products), with SGD and Adam — on layers large
    /// enough to be split.
    #[test]
    fn the_threads_change_nothing_but_the_time() {
        let (inputs, hidden) = (300, 250);
        assert!(inputs * hidden >= PARALLEL_MIN_WEIGHTS, "the first layer is split");
        assert!(parallel_block(2, inputs * hidden, hidden) < hidden);
        assert_eq!(parallel_block(1, inputs * hidden, hidden), hidden);
        assert_eq!(parallel_block(2, 100, 10), 10, "a small layer stays on one thread");
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let x = Array2::from_shape_fn((160, inputs), |(i, j)| {
            if (i + j) % 7 == 0 { 0.0 } else { rng.random::<f64>() }
        });
        let t: Vec<usize> = (0..160).map(|i| i % 3).collect();
        for (optimizer, batch, objects) in [
            (Optimizer::Sgd, 1, 24),
            (Optimizer::Adam, 1, 24),
            (Optimizer::Sgd, 160, 160),
            (Optimizer::Adam, 150, 160),
        ] {
            let params = MlpParams::new()
                .hidden(&hidden.to_string())
                .optimizer(optimizer)
                .learning_rate(0.05)
                .momentum(0.5)
                .epochs(2)
                .batch_size(batch)
                .seed(4)
                .check()
                .expect("valid");
            let x = x.slice(s![..objects, ..]);
            let fit = |threads: usize| {
                Mlp::fit_with_threads(&params, x, &t[..objects], 3, &move || threads).expect("fits")
            };
            let one = fit(1);
            for threads in [2, 3] {
                let (net, report) = fit(threads);
                assert_eq!(net, one.0, "{optimizer} batch {batch}, {threads} threads");
                let bits =
                    |r: &TrainingReport| r.loss.iter().map(|l| l.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&report), bits(&one.1), "{optimizer} batch {batch}");
            }
        }
    }
}
