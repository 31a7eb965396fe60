//! Resampling each object to T time points (DESIGN.md 2.1), so that objects of different
//! lengths become comparable rows of a panel.
//!
//! - [`ResampleMode::Pick`] (the paper's): the readings at indices `round(linspace(0, L−1, T))`,
//!   rounding half away from zero — the first reading, the last, and T−2 equidistant ones.
//!   Where L < T indices repeat.
//! - [`ResampleMode::Interpolate`]: linear interpolation at the same T positions.
//! - [`ResampleMode::Mean`]: the mean of each of T equal segments (piecewise aggregate
//!   approximation); a reading straddling two segments counts in both by its overlap, so L need
//!   not be a multiple of T and L < T works. It averages out sensor noise.
//!
//! Discrete sensors are never averaged: interpolation takes the nearest reading, segment means
//! the state covering most of the segment. A missing reading stays missing where it is needed.

use std::fmt;
use std::str::FromStr;

use crate::panel::{RecordedObject, Series};
use crate::stage::StageError;

/// How the T points are taken from an object's L readings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ResampleMode {
    /// The readings at `round(linspace(0, L−1, T))`.
    #[default]
    Pick,
    /// Linear interpolation at the positions `linspace(0, L−1, T)`.
    Interpolate,
    /// The mean of each of T equal segments.
    Mean,
}

impl ResampleMode {
    /// The mode's name as the CLI spells it.
    pub fn name(self) -> &'static str {
        match self {
            ResampleMode::Pick => "pick",
            ResampleMode::Interpolate => "interpolate",
            ResampleMode::Mean => "mean",
        }
    }
}

impl fmt::Display for ResampleMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ResampleMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pick" => Ok(ResampleMode::Pick),
            "interpolate" => Ok(ResampleMode::Interpolate),
            "mean" => Ok(ResampleMode::Mean),
            other => Err(format!("unknown resampling mode '{other}' (pick, interpolate, mean)")),
        }
    }
}

/// The most points T an object may be resampled to. Every T is further bounded by the data
/// (at most the longest object's readings, [`Resampler::check_longest`]); this bound is for
/// where no data is at hand yet — a plugin's parameters, a model file — so that a typo or an
/// edited file (T = 1e12) is refused before anything is allocated. Longer objects are mined at
/// full resolution with T = 0 (`all`), which keeps every reading.
pub const MAX_TIMEPOINTS: usize = 1_000_000;

/// A checked resampling configuration: T ≥ 2 points by a mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resampler {
    timepoints: usize,
    mode: ResampleMode,
}

impl Resampler {
    /// A resampler to `timepoints` points; fewer than 2 is an error (there is no trend in one),
    /// and so is more than [`MAX_TIMEPOINTS`].
    pub fn new(timepoints: usize, mode: ResampleMode) -> Result<Self, StageError> {
        if timepoints < 2 {
            return Err(StageError::InvalidArgument(format!(
                "timepoints must be at least 2, got {timepoints}"
            )));
        }
        if timepoints > MAX_TIMEPOINTS {
            return Err(StageError::InvalidArgument(format!(
                "timepoints is {timepoints}, above the limit of {MAX_TIMEPOINTS} (0, `all`, \
                 keeps every reading of longer objects)"
            )));
        }
        Ok(Resampler { timepoints, mode })
    }

    /// T checked against the data: more points than the longest object's `longest` readings
    /// would only repeat readings, so it is refused (in `what`'s terms: "dataset 'mira'").
    pub fn check_longest(&self, longest: usize, what: &str) -> Result<(), StageError> {
        if self.timepoints > longest {
            return Err(StageError::InvalidArgument(format!(
                "timepoints is {}, but the longest object of {what} has {longest} readings: T \
                 can be 2 to {longest} (or 0, `all`, to keep every reading)",
                self.timepoints
            )));
        }
        Ok(())
    }

    /// The number of sensors present (a finite value, or a state) at each of the T points the
    /// object resamples to, one point at a time: what resampling would give, without
    /// allocating the T points (the eq. 6 counts of a dry run).
    pub fn present_counts<'a>(
        &self,
        object: &'a RecordedObject,
    ) -> Result<Box<dyn Iterator<Item = u64> + 'a>, StageError> {
        let len = object.len();
        if len == 0 {
            return Err(StageError::InvalidArgument(format!(
                "object '{}' has no readings to resample",
                object.id
            )));
        }
        let mut series: Vec<Box<dyn Iterator<Item = bool> + 'a>> = Vec::new();
        for s in &object.series {
            series.push(match self.points(s, len) {
                Points::Continuous(v) => Box::new(v.map(f64::is_finite)),
                Points::Discrete(v) => Box::new(v.map(|s| s.is_some())),
            });
        }
        Ok(Box::new(
            (0..self.timepoints).map(move |_| {
                series.iter_mut().map(|s| u64::from(s.next().unwrap_or(false))).sum()
            }),
        ))
    }

    /// The number of points T.
    pub fn timepoints(&self) -> usize {
        self.timepoints
    }

    /// The mode.
    pub fn mode(&self) -> ResampleMode {
        self.mode
    }

    /// The object resampled to T points, with `t` = 0, 1, …, T−1.
    pub fn resample(&self, object: &RecordedObject) -> Result<RecordedObject, StageError> {
        let len = object.len();
        if len == 0 {
            return Err(StageError::InvalidArgument(format!(
                "object '{}' has no readings to resample",
                object.id
            )));
        }
        // T points per sensor, reserved fallibly: memory running out is an error naming the
        // object, not an abort of the process.
        let t = self.timepoints;
        let cannot = |e: std::collections::TryReserveError| {
            StageError::InvalidArgument(format!(
                "object '{}': cannot hold {t} time points × {} sensors in memory ({e}); use a \
                 smaller timepoints",
                object.id,
                object.series.len()
            ))
        };
        let plan = self.plan(len).map_err(cannot)?;
        let mut series = Vec::new();
        series.try_reserve_exact(object.series.len()).map_err(cannot)?;
        for s in &object.series {
            series.push(match s {
                Series::Continuous(v) => {
                    let mut out = Vec::new();
                    out.try_reserve_exact(t).map_err(cannot)?;
                    plan.continuous(v, &mut out);
                    Series::Continuous(out)
                }
                Series::Discrete(v) => {
                    let mut out = Vec::new();
                    out.try_reserve_exact(t).map_err(cannot)?;
                    plan.discrete(v, &mut out);
                    Series::Discrete(out)
                }
            });
        }
        Ok(RecordedObject {
            id: object.id.clone(),
            label: object.label.clone(),
            split: object.split,
            t: collect_fallibly(t, (0..t).map(|j| j as f64)).map_err(cannot)?,
            series,
        })
    }

    /// How the T points are taken from an object of `len` readings (at least one), worked out
    /// once for every sensor of the object and every object of that length: the reading
    /// indices, interpolation positions or segment weights. Its memory (O(T + L)) is reserved
    /// fallibly.
    pub fn plan(&self, len: usize) -> Result<ResamplePlan, std::collections::TryReserveError> {
        let t = self.timepoints;
        let len = len.max(1);
        let picks = collect_fallibly(t, pick_indices(len, t))?;
        let mut positions = Vec::new();
        let mut segments = Vec::new();
        let mut weights = Vec::new();
        match self.mode {
            ResampleMode::Pick => {}
            ResampleMode::Interpolate => {
                positions = collect_fallibly(t, (0..t).map(|j| position(j, len, t)))?;
            }
            ResampleMode::Mean => {
                segments.try_reserve_exact(t)?;
                // Each segment covers about L/T readings plus the two it may share.
                weights.try_reserve(len.saturating_add(t.saturating_mul(2)))?;
                for j in 0..t {
                    let from = weights.len();
                    weights.extend(segment_weights(j, len, t));
                    segments.push((from, weights.len()));
                }
            }
        }
        Ok(ResamplePlan { len, mode: self.mode, picks, positions, segments, weights })
    }

    /// The T resampled values of one series of `len` readings, computed as they are taken.
    fn points<'a>(&self, series: &'a Series, len: usize) -> Points<'a> {
        let t = self.timepoints;
        match (self.mode, series) {
            (ResampleMode::Pick, Series::Continuous(v)) => {
                Points::Continuous(Box::new(pick_indices(len, t).map(|i| v[i])))
            }
            (ResampleMode::Pick, Series::Discrete(v)) => {
                Points::Discrete(Box::new(pick_indices(len, t).map(|i| v[i])))
            }
            (ResampleMode::Interpolate, Series::Continuous(v)) => Points::Continuous(Box::new(
                (0..t).map(move |j| interpolated(v, position(j, len, t))),
            )),
            (ResampleMode::Interpolate, Series::Discrete(v)) => {
                Points::Discrete(Box::new(pick_indices(len, t).map(|i| v[i])))
            }
            (ResampleMode::Mean, Series::Continuous(v)) => Points::Continuous(Box::new(
                (0..t).map(move |j| segment_mean(v, segment_weights(j, len, t))),
            )),
            (ResampleMode::Mean, Series::Discrete(v)) => Points::Discrete(Box::new(
                (0..t).map(move |j| segment_state(v, segment_weights(j, len, t), &mut Vec::new())),
            )),
        }
    }
}

/// The number of sensors present at each point of `object` as `resampler` resamples it, or at
/// each reading without one (T = 0, every reading kept); nothing is allocated per point.
pub fn present_counts<'a>(
    resampler: Option<&Resampler>,
    object: &'a RecordedObject,
) -> Result<Box<dyn Iterator<Item = u64> + 'a>, StageError> {
    match resampler {
        Some(r) => r.present_counts(object),
        None => Ok(Box::new((0..object.len()).map(move |i| {
            object
                .series
                .iter()
                .map(|s| {
                    u64::from(match s {
                        Series::Continuous(v) => v.get(i).is_some_and(|x| x.is_finite()),
                        Series::Discrete(v) => v.get(i).is_some_and(|x| x.is_some()),
                    })
                })
                .sum()
        }))),
    }
}

/// The resampled values of one series, as they are computed.
enum Points<'a> {
    /// A continuous sensor's values (NaN: missing).
    Continuous(Box<dyn Iterator<Item = f64> + 'a>),
    /// A discrete sensor's states (None: missing).
    Discrete(Box<dyn Iterator<Item = Option<u32>> + 'a>),
}

/// The value at an interpolation position `(i, frac)`: reading i, or the line between
/// readings i and i + 1; NaN in either neighbour propagates (the value is missing).
fn interpolated(v: &[f64], (i, frac): (usize, f64)) -> f64 {
    if frac == 0.0 { v[i] } else { v[i] * (1.0 - frac) + v[i + 1] * frac }
}

/// The mean of a segment's finite readings weighted by their overlaps (NaN when none is).
fn segment_mean(v: &[f64], weights: impl IntoIterator<Item = (usize, f64)>) -> f64 {
    let (mut sum, mut weight) = (0.0, 0.0);
    for (i, w) in weights {
        if v[i].is_finite() {
            sum += w * v[i];
            weight += w;
        }
    }
    if weight > 0.0 { sum / weight } else { f64::NAN }
}

/// The state covering most of a segment; ties go to the lower state, missing readings do not
/// vote. `scratch` is working memory (its contents do not matter).
fn segment_state(
    v: &[Option<u32>],
    weights: impl IntoIterator<Item = (usize, f64)>,
    scratch: &mut Vec<(u32, f64)>,
) -> Option<u32> {
    scratch.clear();
    for (i, w) in weights {
        if let Some(state) = v[i] {
            match scratch.iter_mut().find(|(s, _)| *s == state) {
                Some((_, acc)) => *acc += w,
                None => scratch.push((state, w)),
            }
        }
    }
    scratch.sort_by_key(|&(s, _)| s);
    scratch
        .iter()
        .fold(None::<(u32, f64)>, |best, &(s, w)| match best {
            Some((_, bw)) if bw >= w => best,
            _ => Some((s, w)),
        })
        .map(|(s, _)| s)
}

/// How a [`Resampler`] takes its T points from objects of one length ([`Resampler::plan`]):
/// the same points [`Resampler::resample`] gives, bit for bit, without working out the
/// indices, positions or weights again for every sensor and object.
#[derive(Debug, Clone)]
pub struct ResamplePlan {
    len: usize,
    mode: ResampleMode,
    /// The reading picked at each point (pick; the nearest reading of a discrete sensor when
    /// interpolating).
    picks: Vec<usize>,
    /// Interpolation: the reading below each point and the fraction past it.
    positions: Vec<(usize, f64)>,
    /// Segment means: each point's range in `weights`.
    segments: Vec<(usize, usize)>,
    /// Segment means: the readings each segment overlaps, with the overlaps.
    weights: Vec<(usize, f64)>,
}

impl ResamplePlan {
    /// The readings L of the objects this plan is for.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never: a plan is for objects of at least one reading (kept for clippy's `len` rule).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The number of points T.
    pub fn timepoints(&self) -> usize {
        self.picks.len()
    }

    /// Calls `f` with each of the T resampled values of continuous readings `v` (L of them;
    /// NaN: missing), in order.
    ///
    /// # Panics
    /// If `v` has fewer than L readings (a programming error).
    pub fn each_continuous(&self, v: &[f64], mut f: impl FnMut(f64)) {
        match self.mode {
            ResampleMode::Pick => self.picks.iter().for_each(|&i| f(v[i])),
            ResampleMode::Interpolate => {
                self.positions.iter().for_each(|&p| f(interpolated(v, p)));
            }
            ResampleMode::Mean => self.segments.iter().for_each(|&(from, to)| {
                f(segment_mean(v, self.weights[from..to].iter().copied()));
            }),
        }
    }

    /// The T resampled values of continuous readings `v`, appended to `out`.
    ///
    /// # Panics
    /// If `v` has fewer than L readings (a programming error).
    pub fn continuous(&self, v: &[f64], out: &mut Vec<f64>) {
        self.each_continuous(v, |x| out.push(x));
    }

    /// The T resampled states of discrete readings `v` (L of them; `None`: missing), appended
    /// to `out`: never averaged — the nearest reading, or the state covering most of a segment.
    ///
    /// # Panics
    /// If `v` has fewer than L readings (a programming error).
    pub fn discrete(&self, v: &[Option<u32>], out: &mut Vec<Option<u32>>) {
        match self.mode {
            ResampleMode::Pick | ResampleMode::Interpolate => {
                out.extend(self.picks.iter().map(|&i| v[i]));
            }
            ResampleMode::Mean => {
                let mut scratch = Vec::new();
                out.extend(self.segments.iter().map(|&(from, to)| {
                    segment_state(v, self.weights[from..to].iter().copied(), &mut scratch)
                }));
            }
        }
    }
}

/// The `n` items of `items` in a vector whose memory is reserved fallibly first.
fn collect_fallibly<T>(
    n: usize,
    items: impl Iterator<Item = T>,
) -> Result<Vec<T>, std::collections::TryReserveError> {
    let mut out = Vec::new();
    out.try_reserve_exact(n)?;
    out.extend(items);
    Ok(out)
}

/// The indices `round(linspace(0, L−1, T))`, rounding half away from zero.
///
/// The position `j·(L−1)/(T−1)` is computed as one division of exact integers, so a position
/// that is exactly k + ½ rounds up, as the definition says (numpy's `linspace` accumulates
/// `j·step` and can land just below).
pub fn pick_indices(len: usize, timepoints: usize) -> impl Iterator<Item = usize> {
    (0..timepoints).map(move |j| {
        if timepoints == 1 {
            return 0;
        }
        let p = (j * (len - 1)) as f64 / (timepoints - 1) as f64;
        (p.round() as usize).min(len - 1)
    })
}

/// The reading index below position j of `linspace(0, L−1, T)` and the fraction past it.
fn position(j: usize, len: usize, timepoints: usize) -> (usize, f64) {
    let num = j * (len - 1);
    let den = timepoints - 1;
    let i = num / den;
    let frac = (num % den) as f64 / den as f64;
    (i.min(len - 1), if i >= len - 1 { 0.0 } else { frac })
}

/// The readings overlapping segment j of T equal segments of [0, L), with their overlaps.
fn segment_weights(j: usize, len: usize, timepoints: usize) -> impl Iterator<Item = (usize, f64)> {
    // Work in units of 1/T of a reading so that the bounds are exact integers.
    let start = j * len;
    let end = (j + 1) * len;
    let first = start / timepoints;
    let last = (end - 1) / timepoints;
    (first..=last).map(move |i| {
        let lo = (i * timepoints).max(start);
        let hi = ((i + 1) * timepoints).min(end);
        (i, (hi - lo) as f64 / timepoints as f64)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(values: Vec<f64>) -> RecordedObject {
        RecordedObject {
            id: "o".into(),
            label: "c".into(),
            split: None,
            t: (0..values.len()).map(|i| i as f64).collect(),
            series: vec![Series::Continuous(values)],
        }
    }

    fn continuous(o: &RecordedObject) -> &[f64] {
        match &o.series[0] {
            Series::Continuous(v) => v,
            Series::Discrete(_) => panic!("expected continuous"),
        }
    }

    #[test]
    fn pick_takes_first_last_and_equidistant_readings() {
        // L = 100, T = 10: positions 0, 11, 22, …, 99 (11 exactly), the paper's setting.
        let idx: Vec<usize> = pick_indices(100, 10).collect();
        assert_eq!(idx, vec![0, 11, 22, 33, 44, 55, 66, 77, 88, 99]);
        // L = 4, T = 3: position 1.5 rounds half away from zero to 2.
        assert_eq!(pick_indices(4, 3).collect::<Vec<_>>(), vec![0, 2, 3]);
        // L = 6, T = 3: 2.5 → 3.
        assert_eq!(pick_indices(6, 3).collect::<Vec<_>>(), vec![0, 3, 5]);
        // L = 12, T = 10: 11/9·j, e.g. j = 5 → 6.11 → 6.
        assert_eq!(pick_indices(12, 10).collect::<Vec<_>>(), vec![0, 1, 2, 4, 5, 6, 7, 9, 10, 11]);
    }

    #[test]
    fn pick_repeats_indices_when_shorter_than_t() {
        assert_eq!(pick_indices(3, 5).collect::<Vec<_>>(), vec![0, 1, 1, 2, 2]);
        assert_eq!(pick_indices(1, 4).collect::<Vec<_>>(), vec![0, 0, 0, 0]);
    }

    #[test]
    fn pick_resamples_values_and_renumbers_time() {
        let r = Resampler::new(3, ResampleMode::Pick).expect("valid");
        let out = r.resample(&object(vec![10.0, 11.0, 12.0, 13.0])).expect("resamples");
        assert_eq!(continuous(&out), &[10.0, 12.0, 13.0]);
        assert_eq!(out.t, vec![0.0, 1.0, 2.0]);
    }

    #[test]
    fn interpolate_is_linear_between_neighbours() {
        let r = Resampler::new(3, ResampleMode::Interpolate).expect("valid");
        let out = r.resample(&object(vec![0.0, 10.0, 20.0, 40.0])).expect("resamples");
        // Positions 0, 1.5, 3.
        assert_eq!(continuous(&out), &[0.0, 15.0, 40.0]);
        let out = r.resample(&object(vec![0.0, f64::NAN, 20.0, 40.0])).expect("resamples");
        assert!(continuous(&out)[1].is_nan(), "a missing neighbour makes the point missing");
    }

    #[test]
    fn segment_means_weigh_straddling_readings_by_overlap() {
        let r = Resampler::new(2, ResampleMode::Mean).expect("valid");
        let out = r.resample(&object(vec![1.0, 2.0, 3.0, 4.0])).expect("resamples");
        assert_eq!(continuous(&out), &[1.5, 3.5]);
        // L = 3, T = 2: segments [0, 1.5) and [1.5, 3); reading 1 counts half in each.
        let out = r.resample(&object(vec![0.0, 3.0, 6.0])).expect("resamples");
        assert_eq!(continuous(&out), &[1.0, 5.0]);
        // Missing readings are left out of the mean.
        let out = r.resample(&object(vec![1.0, f64::NAN, 3.0, 4.0])).expect("resamples");
        assert_eq!(continuous(&out), &[1.0, 3.5]);
        // L < T: each point is the reading it falls in.
        let r = Resampler::new(4, ResampleMode::Mean).expect("valid");
        let out = r.resample(&object(vec![1.0, 2.0])).expect("resamples");
        assert_eq!(continuous(&out), &[1.0, 1.0, 2.0, 2.0]);
    }

    #[test]
    fn discrete_sensors_are_never_averaged() {
        let o = RecordedObject {
            id: "o".into(),
            label: "c".into(),
            split: None,
            t: vec![0.0, 1.0, 2.0, 3.0],
            series: vec![Series::Discrete(vec![Some(0), Some(1), Some(1), None])],
        };
        let mean = Resampler::new(2, ResampleMode::Mean).expect("valid").resample(&o);
        assert_eq!(
            mean.expect("resamples").series[0],
            Series::Discrete(vec![Some(0), Some(1)]),
            "a tie goes to the lower state; missing readings do not vote"
        );
        let interp = Resampler::new(3, ResampleMode::Interpolate).expect("valid").resample(&o);
        assert_eq!(
            interp.expect("resamples").series[0],
            Series::Discrete(vec![Some(0), Some(1), None])
        );
    }

    #[test]
    fn t_is_bounded_by_the_limit_and_by_the_longest_object() {
        let e = Resampler::new(MAX_TIMEPOINTS + 1, ResampleMode::Pick).expect_err("too many");
        assert!(e.to_string().contains("above the limit of 1000000"), "{e}");
        let r = Resampler::new(MAX_TIMEPOINTS, ResampleMode::Pick).expect("at the limit");
        let e = r.check_longest(100, "dataset 'd'").expect_err("longer than the data");
        assert!(e.to_string().contains("longest object of dataset 'd' has 100 readings"), "{e}");
        assert!(
            Resampler::new(100, ResampleMode::Pick).expect("valid").check_longest(100, "d").is_ok()
        );
    }

    #[test]
    fn present_counts_are_those_of_the_resampled_object() {
        let o = RecordedObject {
            id: "o".into(),
            label: "c".into(),
            split: None,
            t: vec![0.0, 1.0, 2.0, 3.0, 4.0],
            series: vec![
                Series::Continuous(vec![1.0, f64::NAN, 3.0, 4.0, f64::NAN]),
                Series::Discrete(vec![Some(0), None, None, Some(1), Some(1)]),
            ],
        };
        for mode in [ResampleMode::Pick, ResampleMode::Interpolate, ResampleMode::Mean] {
            for t in [2, 3, 4, 7] {
                let r = Resampler::new(t, mode).expect("valid");
                let resampled = r.resample(&o).expect("resamples");
                let want: Vec<u64> = (0..t)
                    .map(|j| {
                        let c = match &resampled.series[0] {
                            Series::Continuous(v) => u64::from(v[j].is_finite()),
                            Series::Discrete(_) => unreachable!(),
                        };
                        let d = match &resampled.series[1] {
                            Series::Discrete(v) => u64::from(v[j].is_some()),
                            Series::Continuous(_) => unreachable!(),
                        };
                        c + d
                    })
                    .collect();
                let got: Vec<u64> = r.present_counts(&o).expect("counts").collect();
                assert_eq!(got, want, "{mode} T = {t}");
            }
        }
    }

    #[test]
    fn fewer_than_two_points_and_empty_objects_are_refused() {
        assert!(Resampler::new(1, ResampleMode::Pick).is_err());
        let r = Resampler::new(10, ResampleMode::Pick).expect("valid");
        let err = r.resample(&object(vec![])).expect_err("empty object");
        assert!(err.to_string().contains("object 'o'"), "{err}");
    }
}
