//! The library's progress, shown by Python: each event is handed to a Python callable
//! (`dfr._progress.Bar`: tqdm in notebooks and terminals when installed, else a line on
//! `sys.stderr`). The library's work runs without the GIL; an event takes it for the call only,
//! and running counts are passed on at most ten times a second.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use dfr_app::Progress;
use pyo3::prelude::*;

/// How often running counts reach Python.
const EVERY: Duration = Duration::from_millis(100);

/// Progress handed to a Python callable `callback(event, what, done, total)`, where `event` is
/// `start`, `advance`, `finish` or `step`.
#[derive(Debug)]
pub struct PyProgress {
    callback: Option<Py<PyAny>>,
    last: Mutex<Option<Instant>>,
}

impl PyProgress {
    /// Progress shown by `callback`, or none.
    pub fn new(callback: Option<Py<PyAny>>) -> PyProgress {
        PyProgress { callback, last: Mutex::new(None) }
    }

    fn send(&self, event: &str, what: &str, done: u64, total: Option<u64>) {
        let Some(callback) = &self.callback else { return };
        Python::attach(|py| {
            // A failing progress display must not fail the work: it is shown, then ignored.
            if let Err(e) = callback.call1(py, (event, what, done, total)) {
                e.print(py);
            }
        });
    }
}

impl Progress for PyProgress {
    fn start(&self, what: &str, total: Option<u64>, unit: &str) {
        let _ = unit;
        if let Ok(mut last) = self.last.lock() {
            *last = None;
        }
        self.send("start", what, 0, total);
    }

    fn advance(&self, done: u64) {
        let due = match self.last.lock() {
            Ok(mut last) => {
                let now = Instant::now();
                let due = last.is_none_or(|t| now.duration_since(t) >= EVERY);
                if due {
                    *last = Some(now);
                }
                due
            }
            Err(_) => false,
        };
        if due {
            self.send("advance", "", done, None);
        }
    }

    fn finish(&self) {
        self.send("finish", "", 0, None);
    }

    fn step(&self, message: &str) {
        self.send("step", message, 0, None);
    }
}
