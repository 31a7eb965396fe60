//! A continuous MIRA session: the robot plays actions one after another, in random order with
//! idle gaps between them, read every 0.1 s into one stream with no object ids — what `dfr
//! watch` recognises live — and the true segments beside it, so that recognition can be scored
//! (`dfr simulate mira --stream`, docs/mira.md "A continuous session").
//!
//! Each action is a recording of the MIRA simulator ([`super::mira`]), played by the same code
//! as a dataset's recordings, followed by its idle gap: the robot standing still where the
//! action left it, its sensors still noisy. A recording starts from its own drawn world and pose
//! (the table's distance, the head's and the lift's positions), so the sensors jump where one
//! action hands over to the next, as when a teacher sets the robot up for the next
//! demonstration. Session recordings are numbered from [`SESSION_REP_BASE`], far above any
//! dataset's reps, so a session never replays a recording a model was trained on, whatever
//! the seeds.

use std::io::Write;
use std::path::Path;
use std::time::Duration;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mira::{ACTIONS, READING_INTERVAL_S, play_then_idle, sensors};
use crate::error::SourceError;
use crate::panel::{RecordedObject, SensorMeta, Series};

/// The first rep number a session's recordings use: a dataset of fewer reps per action never
/// holds one of them.
pub const SESSION_REP_BASE: usize = 1 << 40;

/// The random stream of a session's plan (the order of actions and the gaps); the recordings'
/// streams are `rep << 4 | action` with `action` < 14, so 15 is never one of theirs.
const PLAN_STREAM: u64 = 15;

/// What session to play.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionConfig {
    /// Seed of the plan and of every recording.
    pub seed: u64,
    /// How many actions; at least 1.
    pub actions: usize,
    /// The longest idle gap after an action, in readings (each gap is uniform in 0..=this).
    pub max_gap: usize,
}

impl Default for SessionConfig {
    /// 100 actions, seed 0, gaps of up to 1 s.
    fn default() -> Self {
        SessionConfig { seed: 0, actions: 100, max_gap: 10 }
    }
}

/// One action of the session as it truly happened: its first and last reading's time (the
/// recording's, its idle gap excluded) and its name.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueSegment {
    /// Time of the action's first reading (s from the session's start).
    pub start_t: f64,
    /// Time of its last reading.
    pub end_t: f64,
    /// The action.
    pub action: &'static str,
}

/// One action and the idle gap after it, as readings on the session's clock.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionPart {
    /// What truly happened.
    pub segment: TrueSegment,
    /// The action's readings then the gap's; `t` counts from the session's start.
    pub readings: RecordedObject,
}

/// The session's actions, one part at a time (one recording in memory, whatever the length).
#[derive(Debug, Clone)]
pub struct MiraSession {
    config: SessionConfig,
    plan: ChaCha8Rng,
    order: Vec<usize>,
    next: usize,
    readings: usize,
}

impl MiraSession {
    /// A session of `config.actions` actions; 0 actions is an error.
    pub fn new(config: SessionConfig) -> Result<MiraSession, SourceError> {
        if config.actions == 0 {
            return Err(SourceError::Parameter(
                "mira session: actions must be at least 1, got 0".to_string(),
            ));
        }
        let mut plan = ChaCha8Rng::seed_from_u64(config.seed);
        plan.set_stream(PLAN_STREAM);
        Ok(MiraSession { config, plan, order: Vec::new(), next: 0, readings: 0 })
    }

    /// The sensors of every reading, in column order.
    pub fn sensors(&self) -> Vec<SensorMeta> {
        sensors()
    }

    /// The next action and its gap, `None` after the last. The order is random in blocks of
    /// the 14 actions, so each action comes about equally often.
    pub fn next_part(&mut self) -> Result<Option<SessionPart>, SourceError> {
        if self.next >= self.config.actions {
            return Ok(None);
        }
        if self.order.is_empty() {
            self.order = (0..ACTIONS.len()).collect();
            self.order.shuffle(&mut self.plan);
        }
        let action = self.order.pop().unwrap_or_default();
        let gap = self.plan.random_range(0..=self.config.max_gap);
        let rep = SESSION_REP_BASE + self.next;
        let (mut readings, recorded) = play_then_idle(self.config.seed, rep, action, gap)?;
        let first = self.readings;
        readings.t = (first..first + readings.len()).map(|i| i as f64 / 10.0).collect();
        readings.id = format!("session-{:04}", self.next);
        let segment = TrueSegment {
            start_t: readings.t[0],
            end_t: readings.t[recorded.saturating_sub(1)],
            action: ACTIONS[action],
        };
        self.readings += readings.len();
        self.next += 1;
        Ok(Some(SessionPart { segment, readings }))
    }
}

/// What [`write_session`] wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SessionWritten {
    /// Actions played.
    pub actions: usize,
    /// Readings written.
    pub readings: usize,
}

/// Writes a session as CSV, `t,<sensors…>` (a discrete sensor's state by name), to `out`, and
/// its true segments, `start_t,end_t,action`, to `truth`. With `pace`, every reading is
/// flushed and followed by that pause (0.1 s plays it in real time); without, the output is
/// flushed at the end. `out_name` and `truth_name` name the outputs in errors.
pub fn write_session(
    session: &mut MiraSession,
    out: &mut dyn Write,
    out_name: &Path,
    truth: &mut dyn Write,
    truth_name: &Path,
    pace: Option<Duration>,
) -> Result<SessionWritten, SourceError> {
    let at = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SourceError::Io { path: path.clone(), source }
    };
    let meta = session.sensors();
    let mut header = String::from("t");
    for sensor in &meta {
        header.push(',');
        header.push_str(&sensor.name);
    }
    writeln!(out, "{header}").map_err(at(out_name))?;
    writeln!(truth, "start_t,end_t,action").map_err(at(truth_name))?;
    let mut written = SessionWritten { actions: 0, readings: 0 };
    let mut line = String::new();
    while let Some(part) = session.next_part()? {
        let o = &part.readings;
        for i in 0..o.len() {
            line.clear();
            line.push_str(&o.t[i].to_string());
            for (series, sensor) in o.series.iter().zip(&meta) {
                line.push(',');
                match series {
                    Series::Continuous(v) => line.push_str(&v[i].to_string()),
                    Series::Discrete(v) => {
                        let state = v[i]
                            .and_then(|s| sensor.kind.states().and_then(|st| st.get(s as usize)));
                        line.push_str(state.map_or("", String::as_str));
                    }
                }
            }
            writeln!(out, "{line}").map_err(at(out_name))?;
            if let Some(pause) = pace {
                out.flush().map_err(at(out_name))?;
                std::thread::sleep(pause);
            }
        }
        let s = &part.segment;
        writeln!(truth, "{},{},{}", s.start_t, s.end_t, s.action).map_err(at(truth_name))?;
        if pace.is_some() {
            truth.flush().map_err(at(truth_name))?;
        }
        written.actions += 1;
        written.readings += o.len();
    }
    out.flush().map_err(at(out_name))?;
    truth.flush().map_err(at(truth_name))?;
    Ok(written)
}

/// The pause between two readings when a session plays in real time.
pub fn realtime_pace() -> Duration {
    Duration::from_secs_f64(READING_INTERVAL_S)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulator::mira::{MiraConfig, MiraSimulator};

    fn parts(config: SessionConfig) -> Vec<SessionPart> {
        let mut session = MiraSession::new(config).expect("valid");
        let mut out = Vec::new();
        while let Some(part) = session.next_part().expect("plays") {
            out.push(part);
        }
        out
    }

    #[test]
    fn a_session_is_seeded_and_covers_every_action() {
        let config = SessionConfig { seed: 3, actions: 30, max_gap: 10 };
        let a = parts(config);
        assert_eq!(a, parts(config));
        assert_ne!(a, parts(SessionConfig { seed: 4, ..config }));
        assert_eq!(a.len(), 30);
        for action in ACTIONS {
            assert!(a.iter().any(|p| p.segment.action == action), "{action} never played");
        }
        assert!(MiraSession::new(SessionConfig { actions: 0, ..config }).is_err());
    }

    #[test]
    fn segments_tile_the_session_clock_with_gaps() {
        let all = parts(SessionConfig { seed: 1, actions: 40, max_gap: 10 });
        let mut next = 0usize;
        let mut gaps = Vec::new();
        for p in &all {
            let o = &p.readings;
            assert!((o.t[0] - next as f64 / 10.0).abs() < 1e-9, "{}", o.id);
            for pair in o.t.windows(2) {
                assert!(((pair[1] - pair[0]) - 0.1).abs() < 1e-9);
            }
            let s = &p.segment;
            assert_eq!(s.start_t, o.t[0]);
            assert!(s.end_t > s.start_t + 1.0, "{s:?}: an action lasts more than 1 s");
            let end = *o.t.last().expect("readings");
            let gap = ((end - s.end_t) * 10.0).round() as usize;
            assert!(gap <= 10, "{s:?}: gap {gap}");
            gaps.push(gap);
            next += o.len();
        }
        assert!(gaps.iter().min() < Some(&3), "gaps vary: {gaps:?}");
        assert!(gaps.iter().max() > Some(&6), "gaps vary: {gaps:?}");
    }

    #[test]
    fn an_action_is_the_simulators_recording_then_idle() {
        let part = &parts(SessionConfig { seed: 5, actions: 1, max_gap: 10 })[0];
        let action = ACTIONS.iter().position(|a| *a == part.segment.action).expect("known");
        let sim = MiraSimulator::new(MiraConfig { seed: 5, reps: 1 }).expect("valid");
        let (alone, len) = play_then_idle(5, SESSION_REP_BASE, action, 0).expect("plays");
        assert_eq!(alone.len(), len);
        let recorded = ((part.segment.end_t - part.segment.start_t) * 10.0).round() as usize + 1;
        assert_eq!(recorded, len);
        assert_eq!(alone.series.iter().map(|s| s.len()).min(), Some(len));
        for (a, b) in part.readings.series.iter().zip(&alone.series) {
            match (a, b) {
                (Series::Continuous(x), Series::Continuous(y)) => assert_eq!(&x[..len], &y[..]),
                (Series::Discrete(x), Series::Discrete(y)) => assert_eq!(&x[..len], &y[..]),
                _ => panic!("kinds differ"),
            }
        }
        // The dataset's recording (rep 0) is another draw: a session never replays it.
        assert_ne!(sim.recording(0, action).expect("in range").series, alone.series);
    }

    #[test]
    fn the_stream_and_truth_files_are_csv_with_the_session_clock() {
        let mut session =
            MiraSession::new(SessionConfig { seed: 2, actions: 5, max_gap: 4 }).expect("valid");
        let (mut out, mut truth) = (Vec::new(), Vec::new());
        let written =
            write_session(&mut session, &mut out, Path::new("-"), &mut truth, Path::new("t"), None)
                .expect("written");
        let out = String::from_utf8(out).expect("utf-8");
        let truth = String::from_utf8(truth).expect("utf-8");
        let lines: Vec<&str> = out.lines().collect();
        assert!(lines[0].starts_with("t,wheel_left_mps,"), "{}", lines[0]);
        assert_eq!(lines[0].split(',').count(), 13);
        assert_eq!(lines.len(), written.readings + 1);
        assert_eq!(lines[1].split(',').next(), Some("0"));
        assert!(lines[1].ends_with(",none") || lines[1].ends_with(",contact"), "{}", lines[1]);
        let truth: Vec<&str> = truth.lines().collect();
        assert_eq!(truth[0], "start_t,end_t,action");
        assert_eq!(truth.len(), 6);
        assert_eq!(written.actions, 5);
    }
}
