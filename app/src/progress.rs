//! Progress as an observer: the library says what it is doing and how far it got, and the
//! caller decides how to show it (the CLI: bars on a terminal and log lines; a web server:
//! events; tests: nothing). The library itself never prints.

use dfr_host::pipeline::ChainObserver;

/// Watches long work. Every method has a default that does nothing, and implementations must
/// be shareable between threads (a study fits on every core).
pub trait Progress: Sync {
    /// A piece of work starts: `what`, counting `total` units of `unit` when known.
    fn start(&self, what: &str, total: Option<u64>, unit: &str) {
        let _ = (what, total, unit);
    }

    /// `done` units of the current work are complete (a running count, not an increment).
    fn advance(&self, done: u64) {
        let _ = done;
    }

    /// The current work ended, done or failed.
    fn finish(&self) {}

    /// A step worth a line in the log: a stage fitted, a file written, a repetition scored.
    fn step(&self, message: &str) {
        let _ = message;
    }
}

/// Shows nothing: for tests and for callers that do not want progress.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {}

/// Reports a chain's stages being fitted through a [`Progress`]: each stage is a piece of work
/// of its own, and a step when it is ready.
pub(crate) struct StageProgress<'a> {
    pub(crate) progress: &'a dyn Progress,
    pub(crate) total: usize,
}

impl ChainObserver for StageProgress<'_> {
    fn stage_started(&mut self, index: usize, name: &str, fitting: bool) {
        let doing = if fitting { "fitting" } else { "loading" };
        self.progress.start(
            &format!("stage {}/{} {name}: {doing}", index + 1, self.total),
            None,
            "",
        );
    }

    fn stage_finished(&mut self, index: usize, name: &str, seconds: f64) {
        self.progress.finish();
        self.progress.step(&format!(
            "stage {}/{} {name}: ready in {seconds:.2} s",
            index + 1,
            self.total
        ));
    }
}
