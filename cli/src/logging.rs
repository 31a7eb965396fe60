//! Log lines on stderr: `-v` one line per step of the long commands (info), `-vv` debug,
//! `DFR_LOG` any tracing filter. Colour only on a terminal and never with `NO_COLOR` set, and
//! a log line that cannot be written (stderr closed, `dfr -v … 2>&1 | head`) is dropped rather
//! than turned into a panic or an error.

use std::io::{IsTerminal as _, Write};

/// Writes one log line to stderr past any live progress bar, and ignores a failed write: a
/// log line is never worth stopping the work for, and tracing's own fallback (printing the
/// error with `eprintln!`) would panic on the same closed stderr.
#[derive(Debug)]
struct Stderr;

impl Write for Stderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        crate::progress::suspend(|| {
            let _ = std::io::stderr().lock().write_all(buf);
        });
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let _ = std::io::stderr().flush();
        Ok(())
    }
}

/// Whether log lines are coloured: stderr is a terminal and `NO_COLOR` is unset or empty
/// (<https://no-color.org>).
fn colour() -> bool {
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Installs the log subscriber for `-v` counted `verbose` times (`DFR_LOG` overrides it).
pub fn init(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("DFR_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // A second subscriber (none today) would be an error, not a reason to stop.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| Stderr)
        .with_ansi(colour())
        // Which module logged: noise for `-v`'s steps, useful with `-vv` (and for `DFR_LOG`).
        .with_target(verbose >= 2)
        .log_internal_errors(false)
        .try_init();
}

/// Prints an error line on stderr, ignoring a failed write (there is nowhere left to say it).
pub fn error(message: std::fmt::Arguments<'_>) {
    crate::progress::suspend(|| {
        let _ = writeln!(std::io::stderr().lock(), "error: {message}");
    });
}
