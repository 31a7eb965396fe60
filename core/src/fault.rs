//! Fault injection for the crash-safety tests: with `DFR_FAULT=<point>` in its environment, a
//! `dfr` process kills itself with SIGKILL (no destructor, no flush, exactly as `kill -9`) when
//! it reaches that named point, so a test can stop it between any two steps of a write and
//! check what a crash there leaves. Without the variable a point costs one environment lookup.
//! The points are listed in docs/reliability.md.

/// The environment variable naming the point to die at.
pub const FAULT_VARIABLE: &str = "DFR_FAULT";

/// Dies here if `DFR_FAULT` names this point.
pub fn point(name: &str) {
    if std::env::var_os(FAULT_VARIABLE).is_some_and(|v| v == name) {
        #[cfg(unix)]
        // SAFETY: sending a signal to this very process; SIGKILL cannot be caught.
        unsafe {
            libc::kill(libc::getpid(), libc::SIGKILL);
        }
        std::process::abort();
    }
}
