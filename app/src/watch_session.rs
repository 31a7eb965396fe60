//! A simulated continuous session for `dfr watch` (`dfr simulate mira --stream`), its true
//! segments, and how a watch's decisions score against them (docs/watch.md).

use std::io::Write;
use std::path::Path;

use dfr_core::atomic::AtomicFile;
use dfr_core::simulator::session::{SessionWritten, realtime_pace, write_session};
use dfr_core::simulator::{MiraSession, SessionConfig};
use dfr_store::{OutputFormat, check_output_file};

use crate::error::{Context as _, Result, bail};
use crate::watch::Decision;

/// Plays a MIRA session to `out` (`None`: standard output, flushed as it goes) and its true
/// segments to `truth`; files are checked before anything is played and appear whole or not
/// at all. `realtime` paces the readings at 0.1 s.
pub fn simulate_session(
    root: &Path,
    config: SessionConfig,
    out: Option<&Path>,
    truth: &Path,
    force: bool,
    realtime: bool,
) -> Result<SessionWritten> {
    if let Some(out) = out {
        check_output_file(out, OutputFormat::LongCsv, root, force)?;
        if out == truth {
            bail!("--out and --truth are the same file, {}", out.display());
        }
    }
    check_output_file(truth, OutputFormat::LongCsv, root, force)?;
    let mut session = MiraSession::new(config)?;
    let cannot = |p: &Path| format!("cannot write {}", p.display());
    let truth_file = AtomicFile::create(truth).with_context(|| cannot(truth))?;
    let mut truth_writer = std::io::BufWriter::new(truth_file.file());
    let pace = realtime.then(realtime_pace);
    let written = match out {
        Some(path) => {
            let file = AtomicFile::create(path).with_context(|| cannot(path))?;
            let mut writer = std::io::BufWriter::new(file.file());
            let written =
                write_session(&mut session, &mut writer, path, &mut truth_writer, truth, pace)?;
            drop(writer);
            file.commit().with_context(|| cannot(path))?;
            written
        }
        None => {
            let stdout = std::io::stdout();
            let mut lock = stdout.lock();
            let mut writer = LineFlushed(&mut lock);
            let name = Path::new("standard output");
            write_session(&mut session, &mut writer, name, &mut truth_writer, truth, pace)?
        }
    };
    truth_writer.flush().with_context(|| cannot(truth))?;
    drop(truth_writer);
    truth_file.commit().with_context(|| cannot(truth))?;
    Ok(written)
}

/// Standard output flushed at every line, so a reader downstream (`| dfr watch --input -`)
/// gets each reading as it is played.
struct LineFlushed<'a, W: Write>(&'a mut W);

impl<W: Write> Write for LineFlushed<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.0.write(buf)?;
        if buf[..n].contains(&b'\n') {
            self.0.flush()?;
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

/// One true action read from a truth file.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthRow {
    /// First reading's time.
    pub start_t: f64,
    /// Last reading's time.
    pub end_t: f64,
    /// The action.
    pub action: String,
}

/// Reads a truth file (`start_t,end_t,action` with that header), naming the line of an error.
pub fn read_truth(path: &Path) -> Result<Vec<TruthRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, header)) if header.trim() == "start_t,end_t,action" => {}
        _ => bail!("{}: line 1: the header must be 'start_t,end_t,action'", path.display()),
    }
    let mut rows = Vec::new();
    for (i, line) in lines.filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let time =
            |k: usize| fields.get(k).and_then(|s| s.parse::<f64>().ok()).filter(|x| x.is_finite());
        match (time(0), time(1), fields.get(2), fields.len()) {
            (Some(start_t), Some(end_t), Some(action), 3) if start_t <= end_t => {
                rows.push(TruthRow { start_t, end_t, action: action.to_string() })
            }
            _ => bail!(
                "{}: line {}: expected start_t,end_t,action with start_t ≤ end_t, got '{line}'",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(rows)
}

/// How a watch's decisions score against the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionScore {
    /// True actions.
    pub actions: usize,
    /// Decisions made.
    pub decisions: usize,
    /// Actions whose most-overlapping decision names them.
    pub correct: usize,
    /// Actions no decision overlaps.
    pub missed: usize,
    /// Mean of `decided_t − end_t` over the actions named correctly (s).
    pub mean_delay: f64,
    /// Largest such delay (s).
    pub max_delay: f64,
}

impl SessionScore {
    /// `correct / actions`.
    pub fn accuracy(&self) -> f64 {
        if self.actions == 0 { 0.0 } else { self.correct as f64 / self.actions as f64 }
    }
}

/// Scores decisions against true actions: each action is matched to the decision (of any
/// stream) whose window overlaps it longest, and counts as named when that decision names it;
/// its delay is the decision's `decided_t` minus the action's end.
pub fn score_session(truth: &[TruthRow], decisions: &[Decision]) -> SessionScore {
    let mut score = SessionScore {
        actions: truth.len(),
        decisions: decisions.len(),
        correct: 0,
        missed: 0,
        mean_delay: 0.0,
        max_delay: 0.0,
    };
    let mut delays = Vec::new();
    for action in truth {
        let overlap = |d: &Decision| {
            // Readings are instants: a window [s, e] covers the action's readings in it.
            (d.end_t.min(action.end_t) - d.start_t.max(action.start_t)).max(-1.0)
        };
        let best = decisions
            .iter()
            .filter(|d| overlap(d) >= 0.0)
            .max_by(|a, b| overlap(a).total_cmp(&overlap(b)));
        match best {
            None => score.missed += 1,
            Some(d) if d.action == action.action => {
                score.correct += 1;
                delays.push(d.decided_t - action.end_t);
            }
            Some(_) => {}
        }
    }
    if !delays.is_empty() {
        score.mean_delay = delays.iter().sum::<f64>() / delays.len() as f64;
        score.max_delay = delays.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    }
    score
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::watch::Cut;

    fn decision(start_t: f64, end_t: f64, decided_t: f64, action: &str) -> Decision {
        Decision {
            stream: None,
            start_t,
            end_t,
            decided_t,
            readings: 0,
            action: action.into(),
            score: 1.0,
            sure: true,
            scores: Vec::new(),
            cut: Cut::ChangePoint,
            latency: std::time::Duration::ZERO,
        }
    }

    #[test]
    fn actions_are_matched_to_the_longest_overlap() {
        let truth = vec![
            TruthRow { start_t: 0.0, end_t: 4.0, action: "pick".into() },
            TruthRow { start_t: 5.0, end_t: 9.0, action: "put".into() },
            TruthRow { start_t: 10.0, end_t: 12.0, action: "lift".into() },
            TruthRow { start_t: 30.0, end_t: 32.0, action: "drop".into() },
        ];
        let decisions = vec![
            decision(0.0, 4.5, 4.6, "pick"),
            decision(4.6, 6.0, 6.1, "put"),
            decision(6.1, 9.9, 10.0, "lift"),
            decision(10.0, 12.5, 12.6, "lift"),
        ];
        let s = score_session(&truth, &decisions);
        assert_eq!((s.actions, s.decisions, s.correct, s.missed), (4, 4, 2, 1));
        assert!((s.accuracy() - 0.5).abs() < 1e-12);
        assert!((s.mean_delay - 0.6).abs() < 1e-9, "{s:?}");
        assert!((s.max_delay - 0.6).abs() < 1e-9, "{s:?}");
    }

    #[test]
    fn a_truth_file_is_read_or_refused_with_its_line() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("truth.csv");
        std::fs::write(&path, "start_t,end_t,action\n0,2.5,pick\n\n3,4,put\n").expect("write");
        let rows = read_truth(&path).expect("valid");
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1], TruthRow { start_t: 3.0, end_t: 4.0, action: "put".into() });
        std::fs::write(&path, "start_t,end_t,action\n0,2.5,pick\n4,3,put\n").expect("write");
        let e = read_truth(&path).expect_err("end before start");
        assert!(e.to_string().contains("line 3"), "{e}");
        std::fs::write(&path, "a,b\n").expect("write");
        assert!(read_truth(&path).is_err());
    }

    #[test]
    fn a_session_file_pair_is_written_whole_and_checked_first() {
        let dir = tempfile::tempdir().expect("temp dir");
        let root = dir.path().join("ws");
        let (out, truth) = (dir.path().join("s.csv"), dir.path().join("t.csv"));
        let config = SessionConfig { seed: 1, actions: 3, max_gap: 5 };
        let w = simulate_session(&root, config, Some(&out), &truth, false, false).expect("ok");
        assert_eq!(w.actions, 3);
        assert_eq!(read_truth(&truth).expect("truth").len(), 3);
        let lines = std::fs::read_to_string(&out).expect("read").lines().count();
        assert_eq!(lines, w.readings + 1);
        assert!(simulate_session(&root, config, Some(&out), &truth, false, false).is_err());
        assert!(simulate_session(&root, config, Some(&out), &out, true, false).is_err());
    }
}
