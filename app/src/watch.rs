//! Live recognition (`dfr watch`, docs/watch.md): readings arrive one line at a time, each
//! stream keeps a bounded window of its latest readings, a segmenter decides where an action
//! ends, and the window's readings are classified by a saved model through the same chain as
//! `dfr predict` (normaliser, miner, features, classifier), each decision emitted as soon as it
//! is made, with its scores and the boundary-constraint confidence at b = 0.2.
//!
//! Two segmentations: a fixed window of N readings (one decision every N readings), and an
//! automatic one that cuts where the sensors jump together (a change point, [`ChangePoint`]),
//! bounded by a shortest and a longest action. The model's stages see whole objects (the
//! normaliser resamples each to T points), so a decision runs the chain on its window; what is
//! incremental is per reading: the window's push and the change-point statistics, O(sensors).

use std::collections::{HashMap, VecDeque};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use arrow::array::RecordBatchIterator;
use dfr_core::panel::{PanelBatchBuilder, RecordedObject, SensorKind, SensorMeta, Series};
use dfr_host::evaluation::within_boundary;
use dfr_host::pipeline::FittedChain;
use dfr_host::plugin_host::Discovery;
use dfr_plugin_sdk::BatchReader;
use serde_json::{Map, Value, json};

use crate::error::{Context as _, Result, bail};
use crate::features::read_predictions;

/// The boundary-constraint bound a decision's confidence is judged at (the paper's b = 0.2):
/// "sure" when the named action's score is at least 1 − b and every other at most b.
pub const SURE_BOUND: f64 = 0.2;

/// Streams kept at once; a new stream beyond them ends the one fed longest ago.
pub const MAX_STREAMS: usize = 64;

/// A saved model ready to classify windows: the restored chain and the sensors it reads.
pub struct Recogniser {
    chain: FittedChain,
    sensors: Vec<SensorMeta>,
    dataset: String,
}

impl std::fmt::Debug for Recogniser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recogniser").field("dataset", &self.dataset).finish_non_exhaustive()
    }
}

impl Recogniser {
    /// Loads a model saved by `dfr train` (its format, schema and every plugin checked, as
    /// `dfr predict` does).
    pub fn load(path: &Path, plugins: &Discovery) -> Result<Recogniser> {
        let (model, sensors, chain) = crate::model::load(path, plugins)?;
        Ok(Recogniser { chain, sensors, dataset: model.dataset })
    }

    /// The sensors a reading must have, in the model's order.
    pub fn sensors(&self) -> &[SensorMeta] {
        &self.sensors
    }

    /// The dataset the model was trained on.
    pub fn dataset(&self) -> &str {
        &self.dataset
    }

    /// Classifies windows (objects with the model's sensors) in one pass of the chain; returns
    /// each one's predicted class and scores, and the class order of the scores.
    pub fn classify(
        &mut self,
        windows: &[RecordedObject],
    ) -> Result<(Vec<dfr_host::evaluation::Scored>, Vec<String>)> {
        let mut builder = PanelBatchBuilder::new(&self.sensors);
        for w in windows {
            builder.push(w);
        }
        let schema = builder.schema();
        let batch = builder.finish();
        let source = move || -> std::result::Result<BatchReader, String> {
            Ok(Box::new(RecordBatchIterator::new([Ok(batch.clone())], schema.clone())))
        };
        let (rows, classes) = read_predictions(self.chain.stream(&source)?, None)?;
        if rows.len() != windows.len() {
            bail!("the model returned {} predictions for {} windows", rows.len(), windows.len());
        }
        Ok((rows.into_iter().map(|(_, _, s)| s).collect(), classes))
    }
}

/// Where an action's window is cut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segmentation {
    /// Consecutive windows of this many readings, one decision each.
    Fixed(usize),
    /// Cut at change points, see [`ChangePoint`].
    Auto(ChangePointSettings),
}

impl Segmentation {
    /// `auto` or a window length N (at least 2).
    pub fn parse(text: &str) -> Result<Segmentation> {
        let text = text.trim();
        if text == "auto" {
            return Ok(Segmentation::Auto(ChangePointSettings::default()));
        }
        match text.parse::<usize>() {
            Ok(n) if (2..=MAX_WINDOW).contains(&n) => Ok(Segmentation::Fixed(n)),
            _ => bail!(
                "--window: 'auto' or a number of readings from 2 to {MAX_WINDOW}, got '{text}'"
            ),
        }
    }

    /// The most readings a window holds.
    pub fn capacity(&self) -> usize {
        match self {
            Segmentation::Fixed(n) => *n,
            Segmentation::Auto(s) => s.max_len,
        }
    }
}

/// The longest fixed window.
pub const MAX_WINDOW: usize = 100_000;

/// The automatic segmentation's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangePointSettings {
    /// A continuous sensor "jumps" when its step between two readings exceeds this many times
    /// its typical step (the running mean of its absolute steps).
    pub z: f64,
    /// A change point is where at least this many sensors jump at once.
    pub sensors: usize,
    /// The shortest segment, in readings: a change point sooner is not a cut.
    pub min_len: usize,
    /// The longest segment: a window this full is decided without waiting for a change point.
    pub max_len: usize,
    /// Readings whose steps set the first typical steps (no cut before).
    pub warmup: usize,
    /// The weight of a new step in the running mean (its memory is about 1/this readings).
    pub rate: f64,
    /// The most readings a decision trims off a segment's end: the segment and its versions
    /// 2, 4, … readings shorter are classified together and the one the model is surest of
    /// is kept (the idle tail before the next change point is not the action's).
    pub trim: usize,
}

impl Default for ChangePointSettings {
    /// The settings measured on simulated MIRA sessions (docs/watch.md).
    fn default() -> Self {
        ChangePointSettings {
            z: 12.0,
            sensors: 2,
            min_len: 12,
            max_len: 120,
            warmup: 10,
            rate: 0.01,
            trim: 0,
        }
    }
}

/// An online change-point detector over the continuous sensors: a cut where several sensors
/// step far more than they typically do between two readings. Each sensor's typical step is
/// a running mean of its absolute steps (a step is clipped at 4× the mean before it enters, and
/// a cut's steps do not enter), so the detector adapts to each sensor's noise and motion with
/// memory O(sensors), whatever the stream's length.
#[derive(Debug, Clone)]
pub struct ChangePoint {
    settings: ChangePointSettings,
    previous: Option<Vec<f64>>,
    typical: Vec<f64>,
    steps: usize,
}

impl ChangePoint {
    /// A detector with no readings yet.
    pub fn new(settings: ChangePointSettings) -> ChangePoint {
        ChangePoint { settings, previous: None, typical: Vec::new(), steps: 0 }
    }

    /// Takes the next reading's continuous values (the same sensors each time); true when the
    /// step to it is a change point (a new action starts with it).
    pub fn push(&mut self, values: &[f64]) -> bool {
        let Some(previous) = self.previous.as_mut() else {
            self.previous = Some(values.to_vec());
            self.typical = vec![0.0; values.len()];
            return false;
        };
        let s = self.settings;
        let step: Vec<f64> =
            values.iter().zip(previous.iter()).map(|(a, b)| (a - b).abs()).collect();
        previous.copy_from_slice(values);
        self.steps += 1;
        if self.steps <= s.warmup {
            for (m, d) in self.typical.iter_mut().zip(&step) {
                *m += (d - *m) / self.steps as f64;
            }
            return false;
        }
        let jumps = step
            .iter()
            .zip(&self.typical)
            .filter(|(d, m)| d.is_finite() && **d > s.z * m.max(f64::MIN_POSITIVE))
            .count();
        let cut = jumps >= s.sensors;
        if !cut {
            for (m, d) in self.typical.iter_mut().zip(&step) {
                if d.is_finite() {
                    let clipped = if *m > 0.0 { d.min(4.0 * *m) } else { *d };
                    *m += s.rate * (clipped - *m);
                }
            }
        }
        cut
    }
}

/// One reading of a stream: its time and one value per model sensor (a discrete sensor's state
/// index as a number).
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// The reading's time.
    pub t: f64,
    /// The values, in the model's sensor order.
    pub values: Vec<f64>,
}

/// The latest readings of one stream, at most `capacity`.
#[derive(Debug, Clone)]
pub struct Window {
    readings: VecDeque<Reading>,
    capacity: usize,
}

impl Window {
    /// An empty window of at most `capacity` readings (at least 1).
    pub fn new(capacity: usize) -> Window {
        let capacity = capacity.max(1);
        Window { readings: VecDeque::with_capacity(capacity.min(4096)), capacity }
    }

    /// Adds a reading, dropping the oldest when full.
    pub fn push(&mut self, reading: Reading) {
        if self.readings.len() == self.capacity {
            self.readings.pop_front();
        }
        self.readings.push_back(reading);
    }

    /// Readings held.
    pub fn len(&self) -> usize {
        self.readings.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.readings.is_empty()
    }

    /// Whether it holds `capacity` readings.
    pub fn is_full(&self) -> bool {
        self.readings.len() == self.capacity
    }

    /// Empties it, returning the readings as an object with `sensors` (the id as given).
    pub fn take(&mut self, id: String, sensors: &[SensorMeta]) -> RecordedObject {
        let readings: Vec<Reading> = self.readings.drain(..).collect();
        let series = sensors
            .iter()
            .enumerate()
            .map(|(k, s)| match s.kind {
                SensorKind::Continuous => {
                    Series::Continuous(readings.iter().map(|r| r.values[k]).collect())
                }
                SensorKind::Discrete { .. } => Series::Discrete(
                    readings.iter().map(|r| Some(r.values[k].max(0.0) as u32)).collect(),
                ),
            })
            .collect();
        RecordedObject {
            id,
            label: String::new(),
            split: None,
            t: readings.iter().map(|r| r.t).collect(),
            series,
        }
    }
}

/// Why a window was decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cut {
    /// A change point: the next action started.
    ChangePoint,
    /// The window was full (the fixed window's length, or auto's longest segment).
    Full,
    /// The stream ended (end of input, or the stream was dropped for a newer one).
    End,
}

impl Cut {
    /// The cut's name in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Cut::ChangePoint => "change_point",
            Cut::Full => "full",
            Cut::End => "end",
        }
    }
}

/// One recognised action.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The stream (the recording id of the input; `None` when it has none).
    pub stream: Option<String>,
    /// The window's first and last reading's time.
    pub start_t: f64,
    /// See `start_t`.
    pub end_t: f64,
    /// The time of the reading on whose arrival the decision was made (`end_t` at the end of
    /// a stream): `decided_t − end_t` of the true action is the recognition's delay.
    pub decided_t: f64,
    /// Readings in the window.
    pub readings: usize,
    /// The recognised action.
    pub action: String,
    /// Its score.
    pub score: f64,
    /// Whether the decision passes the boundary constraint at [`SURE_BOUND`].
    pub sure: bool,
    /// Every class's score, in the model's class order.
    pub scores: Vec<(String, f64)>,
    /// Why the window was cut.
    pub cut: Cut,
    /// Wall time from the deciding reading's arrival to the decision.
    pub latency: Duration,
}

impl Decision {
    /// The decision as one JSON object (what `dfr watch --json` prints per line).
    pub fn to_json(&self) -> Value {
        let scores: Map<String, Value> =
            self.scores.iter().map(|(c, x)| (c.clone(), json!(x))).collect();
        json!({
            "stream": self.stream, "start_t": round_t(self.start_t), "end_t": round_t(self.end_t),
            "decided_t": round_t(self.decided_t), "readings": self.readings,
            "action": self.action, "score": self.score, "sure": self.sure,
            "cut": self.cut.name(), "scores": scores,
        })
    }
}

/// A time as written: to the microsecond, so 0.1 steps print as 12.3, not 12.299999999999999.
fn round_t(t: f64) -> f64 {
    (t * 1e6).round() / 1e6
}

/// A line of input that was skipped, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedLine {
    /// The line's number (1 is the header).
    pub line: u64,
    /// What is wrong with it.
    pub message: String,
}

impl std::fmt::Display for SkippedLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {} (skipped)", self.line, self.message)
    }
}

/// Where each model sensor and the time are in an input line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    columns: usize,
    t: usize,
    id: Option<usize>,
    sensors: Vec<usize>,
}

/// The column holding the reading time.
pub const TIME_COLUMN: &str = "t";
/// The column holding a recording id (one stream per id), when present.
pub const ID_COLUMN: &str = "object_id";
/// Columns of a long CSV that are read past (a stream's label is what is recognised).
const IGNORED_COLUMNS: [&str; 2] = ["label", "split"];

impl Layout {
    /// Reads the header line: `t`, every model sensor by name, optionally `object_id` (and
    /// `label`, `split`, read past). A missing sensor or a column the model does not know is
    /// refused, naming it.
    pub fn from_header(header: &str, sensors: &[SensorMeta], input: &str) -> Result<Layout> {
        let names: Vec<&str> =
            header.trim_end_matches(['\r', '\n']).split(',').map(str::trim).collect();
        let find = |name: &str| names.iter().position(|n| *n == name);
        let Some(t) = find(TIME_COLUMN) else {
            bail!("{input}: line 1: the header has no '{TIME_COLUMN}' column: '{}'", header.trim());
        };
        let mut columns = Vec::with_capacity(sensors.len());
        for s in sensors {
            match find(&s.name) {
                Some(i) => columns.push(i),
                None => bail!(
                    "{input}: line 1: the model reads sensor '{}', which the header lacks",
                    s.name
                ),
            }
        }
        for (i, name) in names.iter().enumerate() {
            let known = i == t
                || *name == ID_COLUMN
                || IGNORED_COLUMNS.contains(name)
                || columns.contains(&i);
            if !known {
                bail!("{input}: line 1: column '{name}' is no sensor of the model");
            }
            if names[..i].contains(name) {
                bail!("{input}: line 1: column '{name}' appears twice");
            }
        }
        Ok(Layout { columns: names.len(), t, id: find(ID_COLUMN), sensors: columns })
    }

    /// Reads one line: its stream id (when the input has one) and the reading, or what is
    /// wrong with it.
    pub fn parse<'a>(
        &self,
        line: &'a str,
        sensors: &[SensorMeta],
    ) -> std::result::Result<(Option<&'a str>, Reading), String> {
        let fields: Vec<&str> = line.trim_end_matches(['\r', '\n']).split(',').collect();
        if fields.len() != self.columns {
            return Err(format!("{} fields, the header has {}", fields.len(), self.columns));
        }
        let t = fields[self.t].trim();
        let t: f64 = t.parse().map_err(|_| format!("time '{t}' is not a number"))?;
        if !t.is_finite() {
            return Err(format!("time {t} is not finite"));
        }
        let mut values = Vec::with_capacity(sensors.len());
        for (s, &i) in sensors.iter().zip(&self.sensors) {
            let text = fields[i].trim();
            let value = match s.kind.states() {
                None => match text.parse::<f64>() {
                    Ok(v) if v.is_finite() => v,
                    _ => return Err(format!("{}: '{text}' is not a finite number", s.name)),
                },
                Some(states) => match states.iter().position(|x| x == text) {
                    Some(k) => k as f64,
                    None => {
                        return Err(format!(
                            "{}: '{text}' is not one of its states ({})",
                            s.name,
                            states.join(", ")
                        ));
                    }
                },
            };
            values.push(value);
        }
        let id = self.id.map(|i| fields[i].trim());
        Ok((id, Reading { t, values }))
    }
}

/// One stream's state: its window, its segmenter and where it is.
#[derive(Debug)]
struct Stream {
    window: Window,
    detector: Option<ChangePoint>,
    continuous: Vec<usize>,
    /// Auto mode: the most readings a decision may trim off the window's end, and the
    /// shortest it may leave; (0, 0) for a fixed window.
    trim: (usize, usize),
    last_t: Option<f64>,
    fed: u64,
}

/// What a watch saw, at its end.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WatchSummary {
    /// Readings taken.
    pub readings: u64,
    /// Lines skipped as malformed.
    pub skipped: u64,
    /// Decisions made.
    pub decisions: u64,
    /// Sure decisions among them.
    pub sure: u64,
    /// Wall time spent on the readings that made no decision (parsing, window, change points).
    pub reading_time: Duration,
    /// Wall time spent on the readings that made one (the chain's pass included).
    pub decision_time: Duration,
    /// Readings that made a decision (or ended an older stream's window with one).
    pub decided_readings: u64,
    /// The longest decision's latency.
    pub max_latency: Duration,
    /// Wall time of the whole watch, waiting for input included.
    pub elapsed: Duration,
}

/// What to watch for, and how.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchRequest {
    /// How windows are cut.
    pub segmentation: Segmentation,
}

/// Reads `input` (a header line, then one reading per line) to its end, emitting each
/// decision through `decided` as soon as it is made and each malformed line through `skipped`
/// (the stream goes on). `input_name` names the input in errors. A header the model cannot
/// read, or an error of `decided` (the output closed), ends the watch with an error.
pub fn watch(
    recogniser: &mut Recogniser,
    input: &mut dyn BufRead,
    input_name: &str,
    request: &WatchRequest,
    decided: &mut dyn FnMut(&Decision) -> Result<()>,
    skipped: &mut dyn FnMut(&SkippedLine),
) -> Result<WatchSummary> {
    let started = Instant::now();
    let sensors = recogniser.sensors().to_vec();
    let continuous: Vec<usize> = sensors
        .iter()
        .enumerate()
        .filter(|(_, s)| s.kind.states().is_none())
        .map(|(k, _)| k)
        .collect();
    let mut summary = WatchSummary::default();
    let mut line = String::new();
    let mut number = 0u64;
    let layout = loop {
        line.clear();
        let read =
            input.read_line(&mut line).with_context(|| format!("cannot read {input_name}"))?;
        number += 1;
        if read == 0 {
            bail!("{input_name}: no header line: the input is empty");
        }
        if !line.trim().is_empty() {
            break Layout::from_header(&line, &sensors, input_name)?;
        }
    };
    let mut streams: HashMap<Option<String>, Stream> = HashMap::new();
    let mut fed = 0u64;
    let mut bytes = Vec::new();
    loop {
        bytes.clear();
        let read = input
            .read_until(b'\n', &mut bytes)
            .with_context(|| format!("cannot read {input_name}"))?;
        if read == 0 {
            break;
        }
        number += 1;
        let arrived = Instant::now();
        let Ok(line) = std::str::from_utf8(&bytes) else {
            summary.skipped += 1;
            skipped(&SkippedLine { line: number, message: "not UTF-8 text".to_string() });
            continue;
        };
        if line.trim().is_empty() {
            continue;
        }
        let (id, reading) = match layout.parse(line, &sensors) {
            Ok(parsed) => parsed,
            Err(message) => {
                summary.skipped += 1;
                skipped(&SkippedLine { line: number, message });
                continue;
            }
        };
        let key = id.map(str::to_string);
        let mut evicted = false;
        if !streams.contains_key(&key) && streams.len() >= MAX_STREAMS {
            let oldest = streams.iter().min_by_key(|(_, s)| s.fed).map(|(k, _)| k.clone());
            if let Some(oldest) = oldest
                && let Some(mut stream) = streams.remove(&oldest)
            {
                let t = stream.last_t.unwrap_or(reading.t);
                let ended = decide(recogniser, &mut stream, &oldest, Cut::End, t, arrived)?;
                evicted = ended.is_some();
                record(&mut summary, ended, decided)?;
            }
        }
        let stream = streams.entry(key.clone()).or_insert_with(|| Stream {
            window: Window::new(request.segmentation.capacity()),
            detector: match request.segmentation {
                Segmentation::Auto(s) => Some(ChangePoint::new(s)),
                Segmentation::Fixed(_) => None,
            },
            continuous: continuous.clone(),
            trim: match request.segmentation {
                Segmentation::Auto(s) => (s.trim, s.min_len),
                Segmentation::Fixed(_) => (0, 0),
            },
            last_t: None,
            fed: 0,
        });
        if let Some(last) = stream.last_t
            && reading.t <= last
        {
            summary.skipped += 1;
            skipped(&SkippedLine {
                line: number,
                message: format!("time {} does not follow the stream's last, {last}", reading.t),
            });
            continue;
        }
        fed += 1;
        stream.fed = fed;
        summary.readings += 1;
        let mut made = None;
        if let Some(detector) = stream.detector.as_mut() {
            let values: Vec<f64> = stream.continuous.iter().map(|&k| reading.values[k]).collect();
            let min_len = match request.segmentation {
                Segmentation::Auto(s) => s.min_len,
                Segmentation::Fixed(_) => 0,
            };
            if detector.push(&values) && stream.window.len() >= min_len {
                made = decide(recogniser, stream, &key, Cut::ChangePoint, reading.t, arrived)?;
            }
        }
        let t = reading.t;
        stream.last_t = Some(t);
        stream.window.push(reading);
        if made.is_none() && stream.window.is_full() {
            made = decide(recogniser, stream, &key, Cut::Full, t, arrived)?;
        }
        if made.is_some() || evicted {
            summary.decision_time += arrived.elapsed();
            summary.decided_readings += 1;
        } else {
            summary.reading_time += arrived.elapsed();
        }
        record(&mut summary, made, decided)?;
    }
    let mut rest: Vec<(Option<String>, Stream)> = streams.into_iter().collect();
    rest.sort_by_key(|(_, s)| s.fed);
    for (key, mut stream) in rest {
        let t = stream.last_t.unwrap_or(0.0);
        let ended = decide(recogniser, &mut stream, &key, Cut::End, t, Instant::now())?;
        record(&mut summary, ended, decided)?;
    }
    summary.elapsed = started.elapsed();
    Ok(summary)
}

/// Counts a decision and hands it on.
fn record(
    summary: &mut WatchSummary,
    decision: Option<Decision>,
    decided: &mut dyn FnMut(&Decision) -> Result<()>,
) -> Result<()> {
    if let Some(d) = decision {
        summary.decisions += 1;
        summary.sure += u64::from(d.sure);
        summary.max_latency = summary.max_latency.max(d.latency);
        decided(&d)?;
    }
    Ok(())
}

/// Classifies a stream's window (emptying it), if it holds at least two readings.
fn decide(
    recogniser: &mut Recogniser,
    stream: &mut Stream,
    key: &Option<String>,
    cut: Cut,
    decided_t: f64,
    arrived: Instant,
) -> Result<Option<Decision>> {
    if stream.window.len() < 2 {
        return Ok(None);
    }
    let object =
        stream.window.take(key.clone().unwrap_or_else(|| "stream".into()), recogniser.sensors());
    // The window and, in auto mode, the window without its last 2, 4, … readings (the idle
    // tail before the next action's change point), all in one pass: the end the model is
    // surest of is the action's.
    let shortest = stream.trim.1.max(2);
    let mut candidates = vec![object];
    for k in (2..=stream.trim.0).step_by(2) {
        if candidates[0].len() < shortest + k {
            break;
        }
        let kept = candidates[0].len() - k;
        let mut shorter = truncated(&candidates[0], kept);
        shorter.id = format!("{}#{kept}", shorter.id);
        candidates.push(shorter);
    }
    let (scored, classes) = recogniser.classify(&candidates)?;
    let top = |s: &dfr_host::evaluation::Scored| s.outputs.iter().copied().fold(f64::MIN, f64::max);
    let Some((chosen, s)) = scored
        .into_iter()
        .enumerate()
        .max_by(|(i, a), (j, b)| top(a).total_cmp(&top(b)).then(j.cmp(i)))
    else {
        bail!("the model returned no prediction")
    };
    let object = &candidates[chosen];
    let readings = object.len();
    let (start_t, end_t) = (object.t[0], object.t[readings - 1]);
    let best = classes.iter().position(|c| *c == s.predicted);
    let score = best.and_then(|k| s.outputs.get(k).copied()).unwrap_or(f64::NAN);
    let sure = within_boundary(&s.outputs, best, SURE_BOUND);
    let scores = classes.into_iter().zip(s.outputs).collect();
    let end_t_window = *candidates[0].t.last().unwrap_or(&end_t);
    Ok(Some(Decision {
        stream: key.clone(),
        start_t,
        end_t,
        decided_t: if cut == Cut::End { end_t_window } else { decided_t },
        readings,
        action: s.predicted,
        score,
        sure,
        scores,
        cut,
        latency: arrived.elapsed(),
    }))
}

/// The first `n` readings of `o`.
fn truncated(o: &RecordedObject, n: usize) -> RecordedObject {
    let series = o
        .series
        .iter()
        .map(|s| match s {
            Series::Continuous(v) => Series::Continuous(v[..n].to_vec()),
            Series::Discrete(v) => Series::Discrete(v[..n].to_vec()),
        })
        .collect();
    RecordedObject {
        id: o.id.clone(),
        label: o.label.clone(),
        split: o.split,
        t: o.t[..n].to_vec(),
        series,
    }
}

/// Where `dfr watch` reads from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// Standard input (`-`).
    Stdin,
    /// A file.
    File(PathBuf),
    /// A TCP server on a loopback address, which `dfr watch` connects to (the robot, or the
    /// program relaying it, serves its readings; `dfr watch` is the client).
    Tcp(std::net::SocketAddr),
}

impl Input {
    /// `-`, `tcp://HOST:PORT` (a loopback address: 127.0.0.0/8 or [::1]) or a file path.
    pub fn parse(text: &str) -> Result<Input> {
        if text == "-" {
            return Ok(Input::Stdin);
        }
        let Some(address) = text.strip_prefix("tcp://") else {
            return Ok(Input::File(PathBuf::from(text)));
        };
        let address: std::net::SocketAddr = address.parse().map_err(|_| {
            crate::AppError::invalid(format!(
                "--input {text}: not an address tcp://IP:PORT (e.g. tcp://127.0.0.1:7000)"
            ))
        })?;
        if !address.ip().is_loopback() {
            bail!(
                "--input {text}: dfr watch connects to loopback addresses only (127.0.0.0/8, [::1])"
            );
        }
        Ok(Input::Tcp(address))
    }

    /// Opens the input for reading line by line.
    pub fn open(&self) -> Result<Box<dyn BufRead + Send>> {
        Ok(match self {
            Input::Stdin => Box::new(std::io::BufReader::new(std::io::stdin())),
            Input::File(path) => Box::new(std::io::BufReader::new(
                std::fs::File::open(path)
                    .with_context(|| format!("cannot open {}", path.display()))?,
            )),
            Input::Tcp(address) => Box::new(std::io::BufReader::new(
                std::net::TcpStream::connect(address)
                    .with_context(|| format!("cannot connect to tcp://{address}"))?,
            )),
        })
    }

    /// How errors name the input.
    pub fn name(&self) -> String {
        match self {
            Input::Stdin => "standard input".to_string(),
            Input::File(path) => path.display().to_string(),
            Input::Tcp(address) => format!("tcp://{address}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensors() -> Vec<SensorMeta> {
        vec![
            SensorMeta::continuous("a"),
            SensorMeta::continuous("b"),
            SensorMeta::discrete("g", ["open", "closed"]),
        ]
    }

    #[test]
    fn the_window_is_bounded_and_becomes_an_object() {
        let mut w = Window::new(3);
        for i in 0..5 {
            w.push(Reading { t: f64::from(i), values: vec![f64::from(i), 0.5, f64::from(i % 2)] });
        }
        assert!(w.is_full());
        assert_eq!(w.len(), 3);
        let o = w.take("s".into(), &sensors());
        assert!(w.is_empty());
        assert_eq!(o.t, [2.0, 3.0, 4.0]);
        assert_eq!(o.series[0], Series::Continuous(vec![2.0, 3.0, 4.0]));
        assert_eq!(o.series[2], Series::Discrete(vec![Some(0), Some(1), Some(0)]));
    }

    /// A noisy level that holds, moves steadily, then jumps in two sensors at once.
    #[test]
    fn change_points_are_joint_jumps_not_motion_or_one_glitch() {
        let mut cp = ChangePoint::new(ChangePointSettings::default());
        let wobble = |i: usize| if i.is_multiple_of(2) { 0.01 } else { -0.01 };
        let mut cuts = Vec::new();
        for i in 0..200 {
            let ramp = if (50..80).contains(&i) { 0.05 * (i - 50) as f64 } else { 0.0 };
            let level = if i >= 120 { 5.0 } else { 0.0 };
            // One sensor alone glitches at 100.
            let glitch = if i == 100 { 3.0 } else { 0.0 };
            let values = [level + ramp + wobble(i) + glitch, level + wobble(i + 1)];
            if cp.push(&values) {
                cuts.push(i);
            }
        }
        assert_eq!(cuts, [120], "a cut at the joint jump only");
    }

    #[test]
    fn the_header_maps_sensors_by_name_and_refuses_what_the_model_lacks() {
        let s = sensors();
        let layout = Layout::from_header("t,g,b,a\n", &s, "in").expect("valid");
        let (id, r) = layout.parse("0.5,closed,2,1", &s).expect("valid");
        assert_eq!((id, r.t, r.values.clone()), (None, 0.5, vec![1.0, 2.0, 1.0]));
        let with_id = Layout::from_header("object_id,label,t,a,b,g", &s, "in").expect("valid");
        assert_eq!(with_id.parse("r1,,0,1,2,open", &s).expect("valid").0, Some("r1"));
        let e = Layout::from_header("t,a,g", &s, "in").expect_err("b missing");
        assert!(e.to_string().contains("sensor 'b'"), "{e}");
        let e = Layout::from_header("t,a,b,g,x", &s, "in").expect_err("x unknown");
        assert!(e.to_string().contains("column 'x'"), "{e}");
        assert!(Layout::from_header("a,b,g", &s, "in").is_err());
        for bad in ["0,1,2", "0,1,x,open", "0,1,2,half", "nan,1,2,open", "0,1,inf,open"] {
            let layout = Layout::from_header("t,a,b,g", &s, "in").expect("valid");
            assert!(layout.parse(bad, &s).is_err(), "{bad}");
        }
    }

    #[test]
    fn window_and_input_arguments_are_checked() {
        assert_eq!(Segmentation::parse("40").expect("n"), Segmentation::Fixed(40));
        assert!(matches!(Segmentation::parse("auto"), Ok(Segmentation::Auto(_))));
        for bad in ["1", "0", "x", "-3"] {
            assert!(Segmentation::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(Input::parse("-").expect("stdin"), Input::Stdin);
        assert!(matches!(Input::parse("tcp://127.0.0.1:7000"), Ok(Input::Tcp(_))));
        assert!(matches!(Input::parse("tcp://[::1]:7000"), Ok(Input::Tcp(_))));
        assert!(Input::parse("tcp://10.0.0.1:7000").is_err(), "not loopback");
        assert!(Input::parse("tcp://localhost").is_err());
        assert_eq!(Input::parse("s.csv").expect("file"), Input::File("s.csv".into()));
    }
}

#[cfg(test)]
mod tuning {
    use super::*;
    use dfr_core::simulator::{MiraSession, SessionConfig};

    /// Where the automatic segmentation cuts a simulated session against its true starts
    /// (`cargo test -p dfr-app --lib watch::tuning -- --ignored --nocapture`).
    #[test]
    #[ignore = "a measurement, printed"]
    fn change_point_settings_on_simulated_sessions() {
        let mut readings: Vec<Vec<f64>> = Vec::new();
        let mut starts = Vec::new();
        let mut session =
            MiraSession::new(SessionConfig { seed: 11, actions: 300, max_gap: 10 }).expect("ok");
        while let Some(part) = session.next_part().expect("plays") {
            starts.push(readings.len());
            let o = &part.readings;
            for i in 0..o.len() {
                readings.push(
                    o.series
                        .iter()
                        .filter_map(|s| match s {
                            Series::Continuous(v) => Some(v[i]),
                            Series::Discrete(_) => None,
                        })
                        .collect(),
                );
            }
        }
        for z in [8.0, 10.0, 12.0, 15.0, 20.0] {
            for k in [2, 3] {
                for rate in [0.01, 0.02] {
                    let s = ChangePointSettings { z, sensors: k, rate, ..Default::default() };
                    let mut cp = ChangePoint::new(s);
                    let (mut cuts, mut len) = (Vec::new(), 0usize);
                    for (i, r) in readings.iter().enumerate() {
                        if cp.push(r) && len >= s.min_len {
                            cuts.push(i);
                            len = 0;
                        }
                        len += 1;
                        if len == s.max_len {
                            len = 0;
                        }
                    }
                    let hits = starts.iter().skip(1).filter(|b| cuts.contains(b)).count();
                    println!(
                        "z {z} k {k} rate {rate}: {hits}/{} starts cut, {} false cuts",
                        starts.len() - 1,
                        cuts.len() - hits
                    );
                }
            }
        }
    }
}
