//! Progress bars for long work, drawn on stderr only when it is a terminal, and the way log
//! lines get past them: a log line written while a bar is on screen would be drawn over by
//! the bar's next frame (or split it in two), so log lines are written through [`suspend`],
//! which clears the live bar, writes, and draws the bar again below.

use std::sync::Mutex;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle, WeakProgressBar};

/// The bars made here that may still be on screen, newest last (weak: a bar that is dropped
/// drops out).
static LIVE: Mutex<Vec<WeakProgressBar>> = Mutex::new(Vec::new());

/// A bar drawing on stderr (hidden unless stderr is a terminal), known to [`suspend`].
fn on_stderr(total: Option<u64>) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(total, ProgressDrawTarget::stderr());
    if let Ok(mut live) = LIVE.lock() {
        live.retain(|b| b.upgrade().is_some_and(|b| !b.is_finished()));
        live.push(bar.downgrade());
    }
    bar
}

/// Runs `write` with the newest unfinished bar cleared from the screen (and drawn again after
/// it), or just runs it when no bar is live. The bar is looked up and the registry's lock
/// released before the bar's own lock is taken, so a bar drawing in another thread never
/// waits on a log line or the other way round.
pub fn suspend<R>(write: impl FnOnce() -> R) -> R {
    let bar = LIVE.lock().ok().and_then(|live| {
        live.iter().rev().filter_map(WeakProgressBar::upgrade).find(|b| !b.is_finished())
    });
    match bar {
        Some(bar) if !bar.is_hidden() => bar.suspend(write),
        _ => write(),
    }
}

/// A bar for `what`: counting `total` units when the size is known (objects with their rate;
/// other units, each taking seconds, with a steady tick so that the elapsed time and the ETA
/// stay current), else a counter of objects or a spinner.
fn bar(what: &str, total: Option<u64>, unit: &str) -> ProgressBar {
    let bar = on_stderr(total);
    let (template, tick) = match (total, unit) {
        (Some(_), "objects") => {
            ("{msg} [{bar:40}] {pos}/{len} objects ({per_sec}, {eta} left)".into(), None)
        }
        (None, "objects") => ("{spinner} {msg} {pos} objects ({per_sec})".into(), None),
        (Some(_), unit) => (
            format!("{{msg}} [{{bar:40}}] {{pos}}/{{len}} {unit} ({{elapsed}}, {{eta}} left)"),
            Some(500),
        ),
        (None, _) => ("{spinner} {msg} ({elapsed})".to_string(), Some(120)),
    };
    let style = ProgressStyle::with_template(&template).map(|s| s.progress_chars("=> "));
    bar.set_style(style.unwrap_or_else(|_| ProgressStyle::default_bar()));
    bar.set_message(what.to_string());
    if let Some(ms) = tick {
        bar.enable_steady_tick(Duration::from_millis(ms));
    }
    bar
}

/// The CLI's [`dfr_app::Progress`]: a bar on stderr for the current piece of work (a counter
/// when its size is known, a spinner otherwise), and each step as an info line of the log.
#[derive(Debug, Default)]
pub struct Bars {
    current: Mutex<Option<ProgressBar>>,
}

impl dfr_app::Progress for Bars {
    fn start(&self, what: &str, total: Option<u64>, unit: &str) {
        let bar = bar(what, total, unit);
        if let Ok(mut current) = self.current.lock()
            && let Some(old) = current.replace(bar)
        {
            old.finish_and_clear();
        }
    }

    fn advance(&self, done: u64) {
        if let Ok(current) = self.current.lock()
            && let Some(bar) = current.as_ref()
        {
            bar.set_position(done);
        }
    }

    fn finish(&self) {
        if let Ok(mut current) = self.current.lock()
            && let Some(bar) = current.take()
        {
            bar.finish_and_clear();
        }
    }

    fn step(&self, message: &str) {
        tracing::info!("{message}");
    }
}
